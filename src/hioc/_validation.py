"""Input checks shared by every public entry point (one message format everywhere)."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from hioc.errors import InvalidParameterError


def check_param(
    owner: str,
    name: str,
    value: Any,
    kind: type | tuple[type, ...],
    low: float | None = None,
    high: float | None = None,
    *,
    closed: str = "neither",
    allow_none: bool = False,
) -> Any:
    """Validate a scalar hyperparameter and return it.

    The message follows scikit-learn's: "The 'temperature' parameter of MaxEntIOC must be a float in
    (0, inf). Got -1 instead." ``closed`` is one of "neither", "left", "right", "both".
    """
    if value is None and allow_none:
        return value
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not (any(_is_kind(value, k) for k in kinds) and _in_range(value, low, high, closed)):
        names = " or ".join(_kind_name(k) for k in kinds)
        interval = ""
        if low is not None or high is not None:
            lb = "[" if closed in ("left", "both") else "("
            rb = "]" if closed in ("right", "both") else ")"
            interval = (
                f" in {lb}{'-inf' if low is None else low}, {'inf' if high is None else high}{rb}"
            )
        none = " or None" if allow_none else ""
        raise InvalidParameterError(
            f"The '{name}' parameter of {owner} must be {_article(names)} {names}{interval}{none}. "
            f"Got {value!r} instead."
        )
    return value


def check_choice(owner: str, name: str, value: Any, choices: tuple[Any, ...]) -> Any:
    """Validate that ``value`` is one of ``choices`` and return it."""
    if value not in choices:
        opts = ", ".join(repr(c) for c in choices)
        raise InvalidParameterError(
            f"The '{name}' parameter of {owner} must be one of {opts}. Got {value!r} instead."
        )
    return value


def _in_range(value: Any, low: float | None, high: float | None, closed: str) -> bool:
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        return low is None and high is None
    if np.isnan(value) or np.isinf(value):
        return False  # every interval here is open at infinity: "(0, inf)" excludes inf
    above = low is None or (value >= low if closed in ("left", "both") else value > low)
    below = high is None or (value <= high if closed in ("right", "both") else value < high)
    return bool(above and below)


def _is_kind(value: Any, kind: type) -> bool:
    if kind is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)
    if kind is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    return isinstance(value, kind)


def _kind_name(kind: type) -> str:
    return {float: "float", int: "int", bool: "bool", str: "str"}.get(kind, kind.__name__)


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"
