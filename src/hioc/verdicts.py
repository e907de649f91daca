"""The stated rules behind every verdict an experiment prints.

An experiment that prints "X performs best", "levels off" or "rises from its minimum" decides it
here, by a rule written down in the function's docstring and repeated in the verdict's ``rule``
text, so that a reader can check the claim against the numbers and a test can check the rule on
constructed inputs (a tie, a still-falling curve, a rising curve, a clear winner).

The rules
---------
* **Best of several methods** (:func:`best_of`): scores come from several seeds, one score per
  method per seed. Method A *beats* method B when a one-sided paired t-test over the seeds
  rejects "the mean of B - A is at most the margin" at level ``alpha`` (for lower-is-better
  scores; the margin is ``rel_margin`` times the mean absolute score of A). The winner is the
  method with the best mean score if it beats every other method; otherwise the methods it does
  not beat tie with it. Fewer than ``min_seeds`` seeds give no verdict.
* **The end of a curve** (:func:`end_trend`): a least-squares line through the last ``window``
  fraction of the curve (at least ``min_points`` points). Its change over that window, relative to
  the range of the whole curve (max - min), decides: within ``+-tol`` the curve is *level*, below
  it is *still falling*, above it *rising*. A range below 1e-12 of the values' size (rounding
  noise) counts as a flat, level curve.
* **Levels off** (:func:`levels_off`): the end is level and the final value is within ``tol`` of
  the range above the curve's minimum ("does not significantly increase from the minimum").
* **Rises from its minimum** (:func:`rises_from_minimum`): the final value is more than ``tol`` of
  the range above the curve's minimum.
* **Over seeds** (:func:`count_outcome`): a per-seed yes/no claim holds ("yes") when it holds on
  every seed, fails ("no") when it holds on none, and is reported as "on k of n seeds" otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from hioc._validation import check_param
from hioc.errors import InvalidParameterError

__all__ = [
    "Ranking",
    "Trend",
    "Verdict",
    "best_of",
    "count_outcome",
    "describe_curve",
    "end_trend",
    "levels_off",
    "mean_se",
    "plus_minus",
    "rises_from_minimum",
]


def mean_se(values: Any, *, finite_only: bool = False) -> tuple[float, float]:
    """Mean and standard error of the mean (``std(ddof=1) / sqrt(n)``) of ``values``.

    ``finite_only`` drops NaN and inf first (a failed trial or an undefined metric). The standard
    error of one value is NaN, as are both numbers for no values.
    """
    x = np.asarray(values, dtype=float).ravel()
    if finite_only:
        x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    se = float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else float("nan")
    return float(x.mean()), se


def plus_minus(mean: float, se: float, digits: int = 1) -> str:
    """``"mean ± se"`` at ``digits`` decimals for a table: ``"-"`` without a mean, the mean alone
    without a standard error."""
    if not np.isfinite(mean):
        return "-"
    if not np.isfinite(se):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {se:.{digits}f}"


@dataclass(frozen=True)
class Verdict:
    """A claim, what we found, by which rule, and the numbers behind it.

    Attributes
    ----------
    claim : str
        The claim in words (the paper's, or ours).
    outcome : str
        ``"yes"``, ``"no"``, ``"tie"``, ``"undetermined"`` or ``"on k of n seeds"``.
    rule : str
        The stated rule that decided ``outcome``.
    evidence : str
        The numbers the rule was applied to.
    """

    claim: str
    outcome: str
    rule: str
    evidence: str

    def to_dict(self) -> dict[str, str]:
        return {
            "claim": self.claim,
            "outcome": self.outcome,
            "rule": self.rule,
            "evidence": self.evidence,
        }


# --------------------------------------------------------------------------------- best of methods


@dataclass(frozen=True)
class Ranking:
    """Outcome of :func:`best_of`.

    Attributes
    ----------
    winner : str or None
        The method that beats every other one, or None (a tie, or too few seeds).
    tied : tuple of str
        The best-mean method and every method it does not beat (just ``(winner,)`` when there
        is a winner; empty when there are too few seeds).
    best_mean : str
        The method with the best mean score.
    means : dict of str to float
        Mean score of every method over the seeds.
    p_values : dict of str to float
        For every other method B: the p-value of "best_mean beats B" (NaN for best_mean itself).
    margin : float
        The margin the differences had to exceed (in score units).
    n_seeds : int
    rule : str
        The rule in words, with its parameters.
    """

    winner: str | None
    tied: tuple[str, ...]
    best_mean: str
    means: dict[str, float]
    p_values: dict[str, float]
    margin: float
    n_seeds: int
    rule: str

    @property
    def determined(self) -> bool:
        """Whether there were enough seeds to apply the rule."""
        return len(self.tied) > 0

    def outcome_for(self, method: str) -> str:
        """``"yes"`` if ``method`` won, ``"tie"`` if it ties for best, ``"no"`` if beaten."""
        if method not in self.means:
            raise InvalidParameterError(
                f"method {method!r} was not ranked; the ranked methods are {sorted(self.means)}."
            )
        if not self.determined:
            return "undetermined"
        if self.winner is not None:
            return "yes" if method == self.winner else "no"
        return "tie" if method in self.tied else "no"

    def summary(self) -> str:
        """The verdict in words, e.g. ``"tie between a and b"`` or ``"a is best"``."""
        if not self.determined:
            return f"undetermined ({self.n_seeds} seed(s))"
        if self.winner is not None:
            return f"{self.winner} is best"
        return "tie between " + ", ".join(self.tied)


def _one_sided_paired_p(diff: np.ndarray, margin: float) -> float:
    """p-value of H0 "mean(diff) <= margin" against "mean(diff) > margin" (paired t-test)."""
    n = diff.size
    excess = diff - margin
    mean = float(excess.mean())
    sd = float(excess.std(ddof=1)) if n > 1 else 0.0
    if sd == 0.0:  # identical differences: the test degenerates to their sign
        return 0.0 if mean > 0 else 1.0
    t = mean / (sd / np.sqrt(n))
    return float(stats.t.sf(t, df=n - 1))


def best_of(
    scores: Mapping[str, Any],
    *,
    lower_is_better: bool = True,
    rel_margin: float = 0.01,
    alpha: float = 0.05,
    min_seeds: int = 3,
) -> Ranking:
    """Which method is best over several seeds, by a paired one-sided t-test with a margin.

    Method A beats method B when a one-sided paired t-test over the seeds rejects
    ``mean(B - A) <= margin`` at level ``alpha`` (signs flipped when higher is better), with
    ``margin = rel_margin * mean(|score of A|)``. The method with the best mean wins if it beats
    every other method; otherwise it ties with every method it does not beat. If all paired
    differences are equal the test reduces to whether they exceed the margin.

    Parameters
    ----------
    scores : mapping of str to array_like of float, each shape (n_seeds,)
        One score per seed for every method; the same seeds in the same order (paired).
    lower_is_better : bool
        True for losses (NLL), False for accuracies.
    rel_margin : float
        The margin as a fraction of the mean absolute score of the best method, >= 0.
    alpha : float
        Level of the test, in (0, 1).
    min_seeds : int
        Fewer seeds than this give an undetermined ranking (no winner, nothing tied), >= 2.

    Returns
    -------
    Ranking
    """
    check_param("best_of", "rel_margin", rel_margin, float, 0.0, None, closed="left")
    check_param("best_of", "alpha", alpha, float, 0.0, 1.0)
    check_param("best_of", "min_seeds", min_seeds, int, 2, None, closed="left")
    if len(scores) < 2:
        raise InvalidParameterError(
            f"best_of needs at least two methods to compare; got {list(scores)}."
        )
    table = {}
    for name, values in scores.items():
        arr = np.asarray(values, dtype=np.float64)
        if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
            raise InvalidParameterError(
                f"the scores of {name!r} must be a non-empty 1-D array of finite floats, one per "
                f"seed; got {values!r}."
            )
        table[str(name)] = arr
    sizes = {a.size for a in table.values()}
    if len(sizes) != 1:
        raise InvalidParameterError(
            "every method needs one score per seed, the same seeds for all (paired); got "
            + ", ".join(f"{k}: {v.size}" for k, v in table.items())
            + " scores."
        )
    n = sizes.pop()
    sign = 1.0 if lower_is_better else -1.0
    means = {k: float(v.mean()) for k, v in table.items()}
    best = min(means, key=lambda k: sign * means[k])
    margin = rel_margin * float(np.mean(np.abs(table[best])))
    direction = "lower" if lower_is_better else "higher"
    rule = (
        f"best of {len(table)} methods over {n} seeds: A beats B when a one-sided paired t-test "
        f"rejects 'A is not {direction} than B by more than {100 * rel_margin:g}% of A's mean' at "
        f"level {alpha:g}; the best-mean method wins if it beats every other, else they tie "
        f"(needs >= {min_seeds} seeds)"
    )
    p_values = {best: float("nan")}
    if n < min_seeds:
        for k in table:
            if k != best:
                p_values[k] = float("nan")
        return Ranking(None, (), best, means, p_values, margin, n, rule)
    tied = [best]
    for k, v in table.items():
        if k == best:
            continue
        p = _one_sided_paired_p(sign * (v - table[best]), margin)
        p_values[k] = p
        if not p < alpha:
            tied.append(k)
    winner = best if len(tied) == 1 else None
    return Ranking(winner, tuple(tied), best, means, p_values, margin, n, rule)


# -------------------------------------------------------------------------------- shape of a curve


@dataclass(frozen=True)
class Trend:
    """Outcome of :func:`end_trend`.

    Attributes
    ----------
    kind : str
        ``"falling"``, ``"level"``, ``"rising"``, or ``"too short"``.
    change : float
        Change of the fitted line over the window (last value minus first), in curve units.
    relative_change : float
        ``change`` divided by the range (max - min) of the whole curve (0 for a flat curve).
    window : int
        Number of points the line was fitted to.
    rule : str
    """

    kind: str
    change: float
    relative_change: float
    window: int
    rule: str


def _curve(values: Any, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise InvalidParameterError(
            f"{name} must be a non-empty 1-D array of finite floats (one value per iteration); "
            f"got shape {arr.shape}."
        )
    return arr


def end_trend(values: Any, *, window: float = 0.2, min_points: int = 5, tol: float = 0.02) -> Trend:
    """Whether a curve is still falling, level or rising at its end.

    A least-squares line is fitted to the last ``max(min_points, round(window * len))`` values;
    its change over those points, divided by the range (max - min) of the whole curve, is
    compared with ``tol``: below ``-tol`` the curve is still falling, above ``+tol`` it is rising,
    otherwise level. A curve with fewer than ``min_points`` values is ``"too short"``.

    Parameters
    ----------
    values : array_like of float, shape (n,)
        The curve, one value per iteration.
    window : float
        Fraction of the curve the end is judged on, in (0, 1].
    min_points : int
        Fewest points of the window, >= 2.
    tol : float
        Largest relative change over the window that still counts as level, >= 0.

    Returns
    -------
    Trend
    """
    y = _curve(values, "values")
    check_param("end_trend", "window", window, float, 0.0, 1.0, closed="right")
    check_param("end_trend", "min_points", min_points, int, 2, None, closed="left")
    check_param("end_trend", "tol", tol, float, 0.0, None, closed="left")
    rule = (
        f"line fitted to the last {100 * window:g}% of the curve (>= {min_points} points): its "
        f"change over them within +-{100 * tol:g}% of the curve's range is level"
    )
    k = max(min_points, round(window * y.size))
    if y.size < min_points:
        return Trend("too short", float("nan"), float("nan"), int(y.size), rule)
    tail = y[-k:]
    x = np.arange(tail.size, dtype=np.float64)
    slope = float(np.polyfit(x, tail, 1)[0]) if tail.size > 1 else 0.0
    change = slope * (tail.size - 1)
    span = _span(y)
    rel = 0.0 if span == 0.0 else change / span
    kind = "falling" if rel < -tol else ("rising" if rel > tol else "level")
    return Trend(kind, change, rel, int(tail.size), rule)


def _span(y: np.ndarray) -> float:
    """The curve's range max - min; 0 when it is below rounding (1e-12 of the values' size)."""
    span = float(y.max() - y.min())
    return 0.0 if span <= 1e-12 * max(1.0, float(np.abs(y).max())) else span


def _drift(y: np.ndarray) -> tuple[float, float]:
    """Final minus minimum, and that divided by the range (0 for a flat curve)."""
    drift = float(y[-1] - y.min())
    span = _span(y)
    return drift, (0.0 if span == 0.0 else drift / span)


def levels_off(values: Any, *, tol: float = 0.02, **trend_kwargs: Any) -> Verdict:
    """Whether a curve levels off without rising significantly from its minimum.

    Holds when :func:`end_trend` finds the end level (with the same ``tol``) and the final value
    is at most ``tol`` times the curve's range above the minimum.

    Parameters
    ----------
    values : array_like of float, shape (n,)
    tol : float
        Relative tolerance, as in :func:`end_trend`.
    **trend_kwargs
        ``window`` and ``min_points`` of :func:`end_trend`.

    Returns
    -------
    Verdict
        ``outcome`` is ``"yes"``, ``"no"`` or ``"undetermined"`` (a too-short curve).
    """
    y = _curve(values, "values")
    trend = end_trend(y, tol=tol, **trend_kwargs)
    _, rel = _drift(y)
    rule = f"{trend.rule}; and final - min <= {100 * tol:g}% of the range"
    evidence = describe_curve(y, tol=tol, **trend_kwargs)
    if trend.kind == "too short":
        return Verdict("levels off", "undetermined", rule, evidence)
    ok = trend.kind == "level" and rel <= tol
    return Verdict("levels off", "yes" if ok else "no", rule, evidence)


def rises_from_minimum(values: Any, *, tol: float = 0.02) -> Verdict:
    """Whether a curve ends more than ``tol`` of its range above its minimum.

    Parameters
    ----------
    values : array_like of float, shape (n,)
    tol : float
        Relative tolerance, >= 0.

    Returns
    -------
    Verdict
    """
    y = _curve(values, "values")
    check_param("rises_from_minimum", "tol", tol, float, 0.0, None, closed="left")
    drift, rel = _drift(y)
    i = int(np.argmin(y))
    rule = f"final - min > {100 * tol:g}% of the curve's range (max - min)"
    evidence = (
        f"min {y[i]:.4g} at iteration {i}, final {y[-1]:.4g} (final - min = {drift:.4g}, "
        f"{100 * rel:.3g}% of the range)"
    )
    return Verdict("rises from its minimum", "yes" if rel > tol else "no", rule, evidence)


def describe_curve(values: Any, *, tol: float = 0.02, **trend_kwargs: Any) -> str:
    """What a curve does, in words: where it starts, its minimum, how it ends.

    For example ``"starts at 717.6, falls to its minimum 653.8 at iteration 77, then rises to
    851.6 (still rising at the end), above its start"``. The end is classified by
    :func:`end_trend`; "back at its start" means the final value is within ``tol`` of the range
    of the start.

    Parameters
    ----------
    values : array_like of float, shape (n,)
    tol : float
    **trend_kwargs
        ``window`` and ``min_points`` of :func:`end_trend`.

    Returns
    -------
    str
    """
    y = _curve(values, "values")
    if y.size == 1:
        return f"a single value {y[0]:.4g}"
    trend = end_trend(y, tol=tol, **trend_kwargs)
    i = int(np.argmin(y))
    last = y.size - 1
    span = _span(y)
    end = {
        "falling": "still falling at the end",
        "level": "level at the end",
        "rising": "still rising at the end",
        "too short": "too short to judge its end",
    }[trend.kind]
    parts = [f"starts at {y[0]:.4g}"]
    if i == 0:
        parts.append("never goes below its start")
    elif i == last:
        parts.append(f"falls to {y[-1]:.4g} at the last iteration ({last})")
    else:
        parts.append(f"falls to its minimum {y[i]:.4g} at iteration {i}")
        if y[-1] - y[i] > tol * span:
            parts.append(f"then rises to {y[-1]:.4g} at iteration {last}")
        else:
            parts.append(f"and ends at {y[-1]:.4g} (iteration {last})")
    text = ", ".join(parts) + f" ({end})"
    if span > 0 and i != last:
        gap = (y[-1] - y[0]) / span
        if abs(gap) <= tol:
            text += "; it ends back at its start value"
        elif gap > 0:
            text += "; it ends above its start value"
    return text


# ------------------------------------------------------------------------------------ over seeds


def count_outcome(flags: Sequence[bool]) -> str:
    """``"yes"`` if every seed's claim holds, ``"no"`` if none does, else ``"on k of n seeds"``.

    Parameters
    ----------
    flags : sequence of bool
        Whether the claim held on each seed (non-empty).
    """
    if len(flags) == 0:
        raise InvalidParameterError("count_outcome needs one flag per seed; got none.")
    k, n = sum(bool(f) for f in flags), len(flags)
    if k == n:
        return "yes"
    if k == 0:
        return "no"
    return f"on {k} of {n} seeds"
