"""Versioned save / load of fitted estimators: one ``.npz`` with arrays and a JSON header.

The header records the estimator class, the file-format version, the hyperparameters and the
optimisation history, so a loaded model is the fitted one, not only its weights.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from hioc.errors import HiocError, InvalidParameterError

FORMAT_VERSION = 1


def save_model(path: str | Path, kind: str, params: dict[str, Any], arrays: dict[str, np.ndarray],
               extra: dict[str, Any] | None = None) -> Path:  # fmt: skip
    """Write ``arrays`` and a header ``{kind, format_version, params, extra}`` to ``path`` (.npz)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    header = {
        "kind": kind,
        "format_version": FORMAT_VERSION,
        "params": params,
        "extra": extra or {},
    }
    if "__header__" in arrays:
        raise InvalidParameterError("'__header__' is reserved in saved model arrays.")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, __header__=np.array(json.dumps(header, default=_plain)), **arrays)
    return path


def load_model(path: str | Path, kind: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a file written by :func:`save_model`; check it holds a ``kind`` model of a known version."""
    path = Path(path)
    if not path.exists():
        raise InvalidParameterError(f"no saved model at {str(path)!r}; check the path.")
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["__header__"]))
            arrays = {k: data[k] for k in data.files if k != "__header__"}
    except (OSError, ValueError, KeyError) as exc:
        raise HiocError(f"{str(path)!r} is not a saved hioc model ({exc}).") from exc
    if header.get("kind") != kind:
        raise HiocError(
            f"{str(path)!r} holds a {header.get('kind')!r} model, not a {kind!r}; load it with its "
            "own class."
        )
    if header.get("format_version", 0) > FORMAT_VERSION:
        raise HiocError(
            f"{str(path)!r} was written by a newer hioc (format {header['format_version']}, this one "
            f"reads up to {FORMAT_VERSION}); upgrade hioc."
        )
    return header, arrays


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} in a model header")
