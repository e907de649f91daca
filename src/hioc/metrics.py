"""Scores of discrete-choice predictions and paired significance tests, shared by the experiments.

A prediction problem here is a sequence of decisions: at decision ``i`` a model gives probabilities
(or non-negative weights) over the ``n_i`` options, and ``chosen[i]`` is the option actually taken
(the next road segment of a taxi, the next edge of a path). Two scores, as in paper 000, Table 2:

* accuracy: the fraction of decisions whose chosen option is the model's most likely one, a tie
  between ``k`` most likely options earning ``1 / k`` (so a uniform guess scores its expected
  accuracy ``mean 1 / n_i``);
* log probability: the average natural log-probability of the chosen option, floored at
  ``log(LOG_FLOOR)`` so that one impossible choice does not make the mean ``-inf``.

:func:`paired_comparison` tests two models on the same decisions: an exact sign test on top-1 credit
and a t-test on log-probabilities over groups of dependent decisions (the trips).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from hioc.errors import InvalidParameterError

__all__ = [
    "LOG_FLOOR",
    "ChoiceScores",
    "choice_metrics",
    "choice_scores",
    "paired_comparison",
]

#: Smallest probability whose log enters the average log-probability (a model that gives the
#: chosen option probability 0 scores log(1e-300) ~ -690.8 there, not -inf).
LOG_FLOOR: float = 1e-300


@dataclass
class ChoiceScores:
    """Per-decision scores of one model (see :func:`choice_scores`).

    Attributes
    ----------
    credit : array of float, shape (M,)
        Top-1 credit: ``1 / k`` if the chosen option is one of ``k`` tied most likely options, else 0.
    log_probability : array of float, shape (M,)
        Natural log-probability of the chosen option, floored at ``log(LOG_FLOOR)``.
    n_floored : int
        Decisions whose chosen option had probability below :data:`LOG_FLOOR`.
    """

    credit: np.ndarray
    log_probability: np.ndarray
    n_floored: int

    @property
    def accuracy(self) -> float:
        """Mean top-1 credit."""
        return float(self.credit.mean())

    @property
    def mean_log_probability(self) -> float:
        """Mean (floored) log-probability of the chosen options."""
        return float(self.log_probability.mean())


def choice_scores(
    probs: list[np.ndarray] | np.ndarray, chosen: Any, *, model: str = "the model"
) -> ChoiceScores:
    """Top-1 credit and log-probability of the chosen option at every decision.

    Each decision's probabilities are normalised to sum to one first (so unnormalised weights,
    such as all ones for the random guess, are fine).

    Parameters
    ----------
    probs : list of array of float, each shape (n_i,), or array of shape (M, n)
        Every decision's probabilities (or non-negative weights) over its options.
    chosen : array of int, shape (M,)
        Index of the option actually taken.
    model : str
        Name of the model, for the error messages.

    Raises
    ------
    InvalidParameterError
        When ``probs`` and ``chosen`` do not match, a chosen index is out of range, or a decision's
        probabilities are negative, non-finite or all zero (the message names the model and the
        decision).
    """
    chosen = np.asarray(chosen, dtype=np.int64)
    if len(probs) != chosen.size or chosen.size == 0:
        raise InvalidParameterError(
            f"probs and chosen must describe the same, non-empty set of decisions; got {len(probs)} "
            f"and {chosen.size}."
        )
    credit = np.empty(chosen.size)
    logp = np.empty(chosen.size)
    n_floored = 0
    for i, (p, c) in enumerate(zip(probs, chosen, strict=True)):
        p = np.asarray(p, dtype=np.float64)
        if not 0 <= c < p.size:
            raise InvalidParameterError(
                f"decision {i} chose option {int(c)}, but {model} gives it {p.size} options; the "
                "chosen index must be in [0, n_options)."
            )
        total = p.sum()
        if not (np.all(np.isfinite(p)) and np.all(p >= 0) and total > 0 and np.isfinite(total)):
            raise InvalidParameterError(
                f"{model} gives decision {i} the probabilities {p.tolist()}: they must be finite, "
                "non-negative and not all zero; check the model's fit (weights, divergence) or "
                "give every option a positive probability."
            )
        p = p / total
        top = p >= p.max() * (1 - 1e-12)
        credit[i] = top[c] / top.sum()
        if p[c] < LOG_FLOOR:
            n_floored += 1
        logp[i] = np.log(max(p[c], LOG_FLOOR))
    return ChoiceScores(credit, logp, n_floored)


def choice_metrics(
    probs: list[np.ndarray] | np.ndarray, chosen: Any, *, model: str = "the model"
) -> tuple[float, float]:
    """Accuracy of the most likely option and average log-probability of the chosen one.

    The means of :func:`choice_scores` (which see for the normalisation, the floor and the errors).

    Returns
    -------
    accuracy : float
        Mean over decisions of ``1 / k`` if the chosen option is one of ``k`` tied most likely
        options, else 0 (so a uniform guess scores its expected accuracy).
    log_probability : float
        Mean natural log-probability of the chosen options (each floored at ``log(LOG_FLOOR)``).
    """
    sc = choice_scores(probs, chosen, model=model)
    return sc.accuracy, sc.mean_log_probability


def paired_comparison(
    credit_a: Any, credit_b: Any, logp_a: Any, logp_b: Any, group: Any = None
) -> dict[str, Any]:
    """Paired comparison of model B with model A on the same decisions (all arrays shape (M,)).

    * Top-1: an exact two-sided sign test (McNemar's exact test when no model ties) on the decisions
      where the two models' top-1 credits differ. A tied top-1 earns ``1 / k`` credit, as in the
      accuracy of :func:`choice_scores`, so a decision counts for the model with the larger credit:
      B right and A tied between two options counts for B, both tied alike counts for neither.
    * Log-probability: a paired t-test over groups. Decisions of one group (a trip: one driver, one
      destination, one route) are not independent, so the unit is the group, and the test is a
      one-sample t-test of the per-group mean differences ``mean_g(logp_b - logp_a)`` against 0.

    Parameters
    ----------
    credit_a, credit_b : array of float
        Top-1 credit of every decision under A and B (see :func:`choice_scores`).
    logp_a, logp_b : array of float
        Log-probability of the chosen option under A and B.
    group : array of int, optional
        Group (trip) of every decision; default: every decision is its own group.

    Returns
    -------
    dict with ``a_error``, ``b_error`` (1 - accuracy), ``b_only`` / ``a_only`` (decisions with the
    larger top-1 credit under that model), ``sign_test_p``, ``mean_logp_diff`` (B - A, per
    decision), ``mean_group_logp_diff``, ``n_groups`` and ``ttest_p`` (None with fewer than two
    groups; 1 or 0 when every group's difference is the same, 0 or not).

    Raises
    ------
    InvalidParameterError
        When the arrays do not all have one value per decision.
    """
    credit_a, credit_b = np.asarray(credit_a, float), np.asarray(credit_b, float)
    logp_a, logp_b = np.asarray(logp_a, float), np.asarray(logp_b, float)
    m = credit_a.size
    if not (credit_b.size == logp_a.size == logp_b.size == m) or m == 0:
        raise InvalidParameterError(
            "credit_a, credit_b, logp_a and logp_b must have one value per decision (same non-empty "
            f"length); got {credit_a.size}, {credit_b.size}, {logp_a.size} and {logp_b.size}."
        )
    group = np.arange(m) if group is None else np.asarray(group)
    if group.shape != (m,):
        raise InvalidParameterError(
            f"group must give the group of every decision, shape ({m},); got shape {group.shape}."
        )
    b_only = int(np.sum(credit_b > credit_a))
    a_only = int(np.sum(credit_a > credit_b))
    n_disc = b_only + a_only
    p_sign = float(stats.binomtest(b_only, n_disc, 0.5).pvalue) if n_disc else 1.0
    diff = logp_b - logp_a
    _, inv = np.unique(group, return_inverse=True)
    per_group = np.bincount(inv, weights=diff) / np.bincount(inv)
    p_t: float | None
    if per_group.size < 2:
        p_t = None
    elif np.ptp(per_group) == 0:  # no spread: the t statistic is 0 or infinite
        p_t = 1.0 if per_group[0] == 0 else 0.0
    else:
        p_t = float(stats.ttest_1samp(per_group, 0.0).pvalue)
    return {
        "a_error": float(1 - credit_a.mean()),
        "b_error": float(1 - credit_b.mean()),
        "b_only": b_only,
        "a_only": a_only,
        "sign_test_p": p_sign,
        "mean_logp_diff": float(diff.mean()),
        "mean_group_logp_diff": float(per_group.mean()),
        "n_groups": int(per_group.size),
        "ttest_p": p_t,
    }
