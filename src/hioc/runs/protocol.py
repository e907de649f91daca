"""The protocol every experiment, picture and benchmark follows.

A runnable module (``hioc.experiments.NAME``, ``hioc.showcase.NAME`` or ``hioc.bench.NAME``, listed
in :mod:`hioc.runs.registry`) defines

* ``Config``: a frozen dataclass whose fields all have defaults, among them ``seed: int``, with a
  classmethod ``quick()`` giving the small variant that CI runs (a few seconds). Fields are ints,
  floats, strs, bools or ``pathlib.Path`` (or ``... | None``); the command line exposes each as
  ``--field-name VALUE``. The same quantity has the same field name everywhere: ``seed``,
  ``max_iter`` (an iteration limit), ``n_nodes``, ``repeats`` (timed repetitions of a benchmark).
* ``run(config, *, progress=True) -> Result``, ``Result`` a subclass of :class:`RunResult`.
  ``progress=False`` keeps it silent (CI, ``--json``).

The module docstring's first line is the description the registry repeats (a test checks that the
two agree).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from hioc._io import to_jsonable
from hioc.errors import HiocError, InvalidParameterError

__all__ = ["RunResult", "config_field_help", "make_config", "markdown_table", "to_jsonable"]

#: The options every command takes, whatever the module (``--out``, ``--seed``, ``--quick``,
#: ``--json``); ``seed`` is a field of every ``Config``, the others are not.
COMMON_OPTIONS: tuple[str, ...] = ("out", "seed", "quick", "json")


class RunResult(ABC):
    """Results that write their own JSON, markdown report and figures."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Everything worth keeping, JSON-serialisable (numpy values are converted on write).

        It holds the run's ``config`` (``dataclasses.asdict``) under the key ``"config"``.
        """

    @abstractmethod
    def to_markdown(self) -> str:
        """A human-readable report: our numbers beside the paper's where the paper has them."""

    def figures(self, out_dir: Path) -> list[Path]:
        """Write the figures as PNG into ``out_dir`` and return their paths (none by default)."""
        return []

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write ``results.json``, ``results.md`` and the figures into ``out_dir``; return the paths.

        Nothing in ``out_dir`` is touched until every file is written: the files go first into a
        temporary folder beside it, then each is moved into place by an atomic rename
        (``results.json`` last, so its presence means the set is complete). A failure while writing
        (a figure that raises, a full disk) leaves ``out_dir`` as it was. Files of an earlier run
        that this run does not write are left alone.

        Raises
        ------
        HiocError
            When ``out_dir`` exists and is not a folder.
        """
        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise HiocError(f"--out {str(out)!r} is a file; give a folder to write the results in.")
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
        try:
            staged = self._write_into(staging)
            out.mkdir(exist_ok=True)
            final = []
            for path in sorted(staged, key=lambda p: p.name == "results.json"):
                try:
                    relative = path.resolve().relative_to(staging.resolve())
                except ValueError as exc:
                    raise HiocError(
                        f"{type(self).__name__}.figures wrote {str(path)!r} outside the folder it "
                        "was given; write every figure inside out_dir."
                    ) from exc
                target = out / relative
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(path, target)
                final.append(target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        # The order the caller sees: results.json, results.md, then the figures.
        return sorted(final, key=lambda p: {"results.json": 0, "results.md": 1}.get(p.name, 2))

    def _write_into(self, folder: Path) -> list[Path]:
        paths = [folder / "results.json", folder / "results.md"]
        paths[0].write_text(json.dumps(self.to_dict(), indent=2, default=to_jsonable) + "\n")
        paths[1].write_text(self.to_markdown().rstrip() + "\n")
        return paths + list(self.figures(folder))


def make_config(config_cls: type, *, quick: bool = False, **overrides: Any) -> Any:
    """``config_cls.quick()`` or ``config_cls()``, with the given fields replaced.

    Parameters
    ----------
    config_cls : type
        A run module's ``Config`` (a dataclass with a ``quick`` classmethod).
    quick : bool
        Start from the small CI variant.
    **overrides
        Field values; None means "keep the default".

    Raises
    ------
    InvalidParameterError
        For a name that is not a field of ``config_cls`` (the message lists the fields).
    """
    fields = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise InvalidParameterError(
            f"{config_cls.__module__}.{config_cls.__qualname__} has no field {unknown[0]!r}; "
            f"choose from {', '.join(sorted(fields))}."
        )
    config = config_cls.quick() if quick else config_cls()
    changes = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(config, **changes) if changes else config


def config_field_help(config_cls: type) -> dict[str, str]:
    """The description of every field in the ``Attributes`` section of a Config's docstring.

    The numpydoc form ``name : type`` (or ``name_a, name_b : type`` for fields that share one
    description) followed by indented lines; the lines are joined. Fields without an entry are
    absent from the result.
    """
    lines = (config_cls.__doc__ or "").splitlines()
    out: dict[str, str] = {}
    fields = {f.name for f in dataclasses.fields(config_cls)}
    in_section, current = False, []
    for i, raw in enumerate(lines):
        line = raw.strip()
        if i + 1 < len(lines) and line and set(lines[i + 1].strip()) == {"-"}:
            in_section, current = line == "Attributes", []  # a section header
            continue
        if not in_section or set(line) == {"-"}:
            continue
        names = [n.strip() for n in line.split(" : ")[0].split(",")]
        if all(n in fields for n in names) and (" : " in line or line in fields):
            current = names
            out.update(dict.fromkeys(names, ""))
        elif line and current:
            for name in current:
                out[name] = (out[name] + " " + line).strip()
        elif not line and current and out[current[0]]:
            current = []
    return out


def markdown_table(headers: list[str], rows: list[list[Any]]) -> str:
    """A GitHub-flavoured markdown table; floats printed with 4 significant digits."""

    def fmt(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return f"{float(v):.4g}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
