"""Progress bars for long loops: shown on a terminal, silent in CI, in pipes and under ``--json``."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")


def progress_enabled(requested: bool = True) -> bool:
    """Whether a progress bar should be drawn: requested, stderr is a terminal, and not in CI."""
    return bool(requested) and sys.stderr.isatty() and not os.environ.get("CI")


def progress(
    iterable: Iterable[T], *, total: int | None = None, desc: str = "", enabled: bool = True
) -> Iterator[T]:
    """Wrap ``iterable`` in a tqdm bar when :func:`progress_enabled` says so."""
    if not progress_enabled(enabled):
        yield from iterable
        return
    yield from tqdm(iterable, total=total, desc=desc, leave=False, file=sys.stderr)


def progress_bar(*, total: int | None, desc: str, enabled: bool = True) -> tqdm:
    """A manually updated tqdm bar (``bar.update(n)``, ``bar.set_postfix(...)``), disabled when quiet."""
    return tqdm(
        total=total, desc=desc, leave=False, file=sys.stderr, disable=not progress_enabled(enabled)
    )
