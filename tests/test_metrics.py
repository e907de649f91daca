"""Choice scores and paired tests (hioc.metrics), by hand on small cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hioc.errors import HiocError, InvalidParameterError
from hioc.metrics import LOG_FLOOR, choice_metrics, choice_scores, paired_comparison


def test_choice_metrics_by_hand():
    probs = [np.array([0.5, 0.5]), np.array([0.7, 0.2, 0.1]), np.array([0.1, 0.9])]
    chosen = np.array([0, 1, 1])
    acc, logp = choice_metrics(probs, chosen)
    # A tie between two options earns half a hit; a miss nothing; a hit one.
    assert acc == pytest.approx((0.5 + 0.0 + 1.0) / 3)
    assert logp == pytest.approx((math.log(0.5) + math.log(0.2) + math.log(0.9)) / 3)


def test_uniform_guess_scores_its_expected_accuracy():
    rng = np.random.default_rng(0)
    sizes = rng.integers(2, 5, size=200)
    probs = [np.full(n, 1.0 / n) for n in sizes]
    chosen = np.array([rng.integers(n) for n in sizes])
    acc, logp = choice_metrics(probs, chosen)
    assert acc == pytest.approx(np.mean(1.0 / sizes))
    assert logp == pytest.approx(np.mean(-np.log(sizes)))


def test_paired_comparison_by_hand():
    # IOHC alone right on decisions 1 and 2, Gibbs alone on decision 3: 2 of 3 discordant pairs,
    # two-sided binomial p = P(X <= 1 or X >= 2 | n=3, 1/2) = 1.
    cg, ci = np.array([1.0, 0.0, 0.0, 1.0]), np.array([1.0, 1.0, 1.0, 0.0])
    lg, li = np.log([0.9, 0.4, 0.3, 0.6]), np.log([0.9, 0.6, 0.7, 0.4])
    out = paired_comparison(cg, ci, lg, li)
    assert (out["b_only"], out["a_only"]) == (2, 1)
    assert out["sign_test_p"] == pytest.approx(1.0)
    assert out["a_error"] == pytest.approx(0.5) and out["b_error"] == pytest.approx(0.25)
    assert out["mean_logp_diff"] == pytest.approx(np.mean(li - lg))
    # Seven discordant pairs all for IOHC: p = 2 / 2**7.
    out = paired_comparison(np.zeros(7), np.ones(7), np.zeros(7), np.ones(7))
    assert out["sign_test_p"] == pytest.approx(2 / 2**7)


def test_choice_metrics_floors_a_zero_probability_and_counts_it():
    probs = [np.array([1.0, 0.0]), np.array([0.25, 0.75])]
    sc = choice_scores(probs, np.array([1, 1]))
    assert sc.n_floored == 1
    assert sc.log_probability[0] == pytest.approx(math.log(1e-300))
    assert np.all(np.isfinite(sc.log_probability))
    assert choice_metrics(probs, np.array([1, 1])) == pytest.approx(
        (0.5, (math.log(1e-300) + math.log(0.75)) / 2)
    )
    # Unnormalised weights are normalised per decision: all ones is the uniform guess.
    assert choice_metrics([np.ones(4)], np.array([2])) == pytest.approx((0.25, math.log(0.25)))


@pytest.mark.parametrize("bad", [[0.0, 0.0], [np.nan, 1.0], [np.inf, 1.0], [-0.5, 1.5]])
def test_choice_metrics_names_the_model_and_decision_of_unusable_probabilities(bad):
    probs = [np.array([0.5, 0.5]), np.array(bad)]
    with pytest.raises(HiocError, match=r"Gibbs \(Full\) gives decision 1 the probabilities"):
        choice_metrics(probs, np.array([0, 0]), model="Gibbs (Full)")


def test_paired_t_test_is_over_trips_by_hand():
    # Log-probability differences 1, 3 (trip 0), 0 (trip 1), 4 (trip 2): per-trip means 2, 0, 4,
    # mean 2, sd 2, t = 2 / (2 / sqrt 3) = sqrt 3 with 2 degrees of freedom. The t distribution
    # with 2 d.o.f. has P(|T| > t) = 1 - t / sqrt(2 + t^2), so p = 1 - sqrt(3 / 5).
    lg = np.zeros(4)
    li = np.array([1.0, 3.0, 0.0, 4.0])
    credit = np.ones(4)
    out = paired_comparison(credit, credit, lg, li, group=np.array([0, 0, 1, 2]))
    assert out["n_groups"] == 3
    assert out["mean_group_logp_diff"] == pytest.approx(2.0)
    assert out["ttest_p"] == pytest.approx(1 - math.sqrt(3 / 5), rel=1e-9)
    # One trip: no test.
    assert paired_comparison(credit, credit, lg, li, group=np.zeros(4, int))["ttest_p"] is None


def test_sign_test_counts_a_tie_as_partial_credit_like_the_accuracy():
    # Decision 0: IOHC right, Gibbs tied between two (credit 1/2) -> for IOHC. Decision 1: both
    # tied alike -> neither. Decision 2: Gibbs tied, IOHC wrong -> for Gibbs. Decisions 3-5: IOHC.
    cg = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])
    ci = np.array([1.0, 0.5, 0.0, 1.0, 1.0, 1.0])
    out = paired_comparison(cg, ci, np.zeros(6), np.zeros(6))
    assert (out["b_only"], out["a_only"]) == (4, 1)
    assert out["sign_test_p"] == pytest.approx(2 * (1 + 5) / 2**5)  # P(X <= 1 or X >= 4 | 5, 1/2)
    assert out["a_error"] == pytest.approx(1 - cg.mean())


def test_choice_metrics_refuses_mismatched_input():
    with pytest.raises(InvalidParameterError, match="same, non-empty set of decisions"):
        choice_metrics([np.array([1.0])], np.array([0, 0]))


def test_log_floor_is_the_documented_value():
    assert LOG_FLOOR == 1e-300


def test_paired_comparison_is_antisymmetric():
    rng = np.random.default_rng(3)
    ca, cb = rng.integers(0, 2, 40).astype(float), rng.integers(0, 2, 40).astype(float)
    la, lb = np.log(rng.uniform(0.1, 1, 40)), np.log(rng.uniform(0.1, 1, 40))
    group = rng.integers(0, 8, 40)
    ab, ba = paired_comparison(ca, cb, la, lb, group), paired_comparison(cb, ca, lb, la, group)
    assert (ab["a_only"], ab["b_only"]) == (ba["b_only"], ba["a_only"])
    assert ab["sign_test_p"] == pytest.approx(ba["sign_test_p"])
    assert ab["ttest_p"] == pytest.approx(ba["ttest_p"])
    assert ab["mean_logp_diff"] == pytest.approx(-ba["mean_logp_diff"])
