"""The protocol every experiment, showcase and benchmark module follows.

A module ``hioc.experiments.NAME`` (``hioc reproduce NAME``), ``hioc.showcase.NAME`` (``hioc show
NAME``) or ``hioc.bench.NAME`` (``hioc bench NAME``) defines

* ``Config``: a frozen dataclass whose fields all have defaults, with a ``seed: int`` field and a
  classmethod ``quick()`` giving the small variant CI runs. Fields are ints, floats, strs, bools or
  ``pathlib.Path`` (or ``... | None``); the CLI exposes each as ``--field-name VALUE``.
* ``run(config, *, progress=True) -> Result`` where ``Result`` subclasses :class:`ExperimentResult`.

The module docstring's first line is the one-line description that ``hioc reproduce --list`` shows.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np


class ExperimentResult(ABC):
    """Results that write their own JSON, markdown table and figures."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Everything worth keeping, JSON-serialisable (numpy values are converted on write)."""

    @abstractmethod
    def to_markdown(self) -> str:
        """A human-readable report: our numbers beside the paper's where the paper has them."""

    def figures(self, out_dir: Path) -> list[Path]:
        """Write the figures as PNG into ``out_dir`` and return their paths (none by default)."""
        return []

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write ``results.json``, ``results.md`` and the figures into ``out_dir``; return the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / "results.json", out / "results.md"]
        paths[0].write_text(json.dumps(self.to_dict(), indent=2, default=to_jsonable) + "\n")
        paths[1].write_text(self.to_markdown().rstrip() + "\n")
        return paths + self.figures(out)


def to_jsonable(value: Any) -> Any:
    """``json.dumps`` fallback for numpy scalars and arrays and paths."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot serialise {type(value).__name__} to JSON")


def markdown_table(headers: list[str], rows: list[list[Any]]) -> str:
    """A GitHub-flavoured markdown table; floats printed with 4 significant digits."""

    def fmt(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return f"{float(v):.4g}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
