"""The rules behind printed verdicts, checked on constructed inputs (hioc.verdicts)."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from hioc.errors import InvalidParameterError
from hioc.verdicts import (
    best_of,
    count_outcome,
    describe_curve,
    end_trend,
    levels_off,
    mean_se,
    plus_minus,
    rises_from_minimum,
)

# ---------------------------------------------------------------------------------------- best_of


def test_the_issue_numbers_are_a_tie():
    """Issue 11's three seeds: soft backup 653.8/710.2/564.2 vs perceptron 656.3/710.8/559.9."""
    r = best_of(
        {
            "soft_backup": [653.8, 710.2, 564.2],
            "perceptron": [656.3, 710.8, 559.9],
            "replacement": [707.1, 760.0, 560.3],
        }
    )
    assert r.winner is None
    assert {"soft_backup", "perceptron"} <= set(r.tied)
    assert r.outcome_for("soft_backup") == "tie"
    assert r.summary().startswith("tie between")


def test_a_clear_winner_wins_and_the_others_lose():
    rng = np.random.default_rng(0)
    base = rng.uniform(500, 700, 5)
    r = best_of({"a": base, "b": base + 50 + rng.normal(0, 2, 5), "c": base * 1.2})
    assert r.winner == "a" and r.tied == ("a",)
    assert r.outcome_for("a") == "yes"
    assert r.outcome_for("b") == r.outcome_for("c") == "no"
    assert all(p < 0.05 for k, p in r.p_values.items() if k != "a")


def test_higher_is_better_flips_the_direction():
    r = best_of({"a": [0.9, 0.8, 0.85], "b": [0.5, 0.4, 0.45]}, lower_is_better=False)
    assert r.winner == "a"
    r = best_of({"a": [0.9, 0.8, 0.85], "b": [0.5, 0.4, 0.45]}, lower_is_better=True)
    assert r.winner == "b"


def test_a_consistent_difference_inside_the_margin_is_a_tie():
    """Better on every seed, by 0.5% each time: within the 1% margin, so a tie."""
    a = np.array([100.0, 200.0, 300.0, 400.0])
    r = best_of({"a": a, "b": a * 1.005})
    assert r.winner is None and set(r.tied) == {"a", "b"}
    # The same differences clear a margin of 0.1%.
    assert best_of({"a": a, "b": a * 1.005}, rel_margin=0.001).winner == "a"


def test_a_large_but_inconsistent_difference_is_a_tie():
    """Much better on average, but worse on one seed of three: not significant at 5%."""
    r = best_of({"a": [100.0, 100.0, 130.0], "b": [160.0, 170.0, 120.0]})
    assert r.best_mean == "a" and r.winner is None and set(r.tied) == {"a", "b"}


def test_too_few_seeds_give_no_verdict():
    r = best_of({"a": [1.0, 2.0], "b": [5.0, 6.0]})
    assert not r.determined and r.winner is None and r.tied == ()
    assert r.outcome_for("a") == "undetermined"


def test_p_value_matches_scipy_paired_t_test_without_margin():
    rng = np.random.default_rng(3)
    a = rng.normal(10, 1, 6)
    b = a + rng.normal(0.5, 1, 6)
    r = best_of({"a": a, "b": b}, rel_margin=0.0)
    best, other = (a, b) if r.best_mean == "a" else (b, a)
    want = stats.ttest_rel(other, best, alternative="greater").pvalue
    name = "b" if r.best_mean == "a" else "a"
    assert r.p_values[name] == pytest.approx(want, rel=1e-10)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(3, 8).flatmap(
        lambda n: st.tuples(
            st.lists(st.floats(1, 1000), min_size=n, max_size=n),
            st.lists(st.floats(1, 1000), min_size=n, max_size=n),
            st.lists(st.floats(1, 1000), min_size=n, max_size=n),
        )
    ),
    st.floats(0.01, 100.0),
    st.randoms(use_true_random=False),
)
def test_ranking_is_invariant_to_scale_and_seed_order(cols, scale, rnd):
    scores = {k: np.array(v) for k, v in zip("abc", cols, strict=True)}
    r = best_of(scores)
    order = list(range(len(cols[0])))
    rnd.shuffle(order)
    r2 = best_of({k: v[order] * scale for k, v in scores.items()})
    assert (r2.winner, set(r2.tied)) == (r.winner, set(r.tied))
    # The winner, if any, has the best mean; a tie always contains the best-mean method.
    assert r.best_mean in r.tied
    assert r.best_mean == min(r.means, key=r.means.get)


def test_best_of_refuses_bad_input():
    with pytest.raises(InvalidParameterError, match="one score per seed"):
        best_of({"a": [1.0, 2.0, 3.0], "b": [1.0, 2.0]})
    with pytest.raises(InvalidParameterError, match="at least two methods"):
        best_of({"a": [1.0, 2.0, 3.0]})
    with pytest.raises(InvalidParameterError, match="finite"):
        best_of({"a": [1.0, np.nan, 3.0], "b": [1.0, 2.0, 3.0]})
    with pytest.raises(InvalidParameterError, match="'alpha' parameter of best_of"):
        best_of({"a": [1.0, 2.0, 3.0], "b": [1.0, 2.0, 3.0]}, alpha=1.5)


# ----------------------------------------------------------------------------------------- curves

IT = np.arange(300, dtype=float)
STILL_FALLING = 700 - 250 * (1 - np.exp(-IT / 400))  # far from its plateau at 300 iterations
LEVELLED = 700 - 250 * (1 - np.exp(-IT / 30))  # at its plateau long before the end
RISING = 700 - 60 * np.exp(-(((IT - 77) / 40) ** 2)) + 0.5 * np.maximum(IT - 77, 0)  # dip, climb
BACK_TO_START = np.concatenate([np.linspace(717.6, 653.8, 78), np.linspace(653.8, 717.6, 223)])


def test_still_falling_curve():
    t = end_trend(STILL_FALLING)
    assert t.kind == "falling" and t.change < 0
    v = levels_off(STILL_FALLING)
    assert v.outcome == "no"
    assert "falls to" in v.evidence and "at the last iteration" in v.evidence
    assert "still falling" in v.evidence
    assert rises_from_minimum(STILL_FALLING).outcome == "no"


def test_levelled_curve():
    assert end_trend(LEVELLED).kind == "level"
    assert levels_off(LEVELLED).outcome == "yes"
    assert rises_from_minimum(LEVELLED).outcome == "no"


def test_rising_curve():
    t = end_trend(RISING)
    assert t.kind == "rising" and t.change > 0
    assert levels_off(RISING).outcome == "no"
    v = rises_from_minimum(RISING)
    assert v.outcome == "yes" and "at iteration 77" in v.evidence
    text = describe_curve(RISING)
    assert "minimum" in text and "then rises" in text and "still rising at the end" in text


def test_curve_that_returns_to_its_start_says_so():
    text = describe_curve(BACK_TO_START)
    assert "at iteration 77" in text and "back at its start value" in text


def test_flat_curve_is_level_and_never_below_its_start():
    flat = np.full(50, 3.0)
    assert end_trend(flat).kind == "level" and end_trend(flat).relative_change == 0.0
    assert levels_off(flat).outcome == "yes"
    assert "never goes below its start" in describe_curve(flat)


def test_rounding_noise_is_a_flat_curve():
    """A step of 4e-205 is below rounding: level, before and after adding 1 (hypothesis found it)."""
    y = np.array([0.0, 3.97e-205, 0.0, 0.0, 0.0])
    assert end_trend(y).kind == end_trend(y + 1.0).kind == "level"
    assert end_trend(y).relative_change == 0.0


def test_too_short_curve_is_undetermined():
    assert end_trend([3.0, 2.0, 1.0]).kind == "too short"
    assert levels_off([3.0, 2.0, 1.0]).outcome == "undetermined"


@settings(max_examples=40, deadline=None)
@given(
    # Values on a 0.01 grid: a series whose range is ~1e-246 loses its shape in y + 1.
    st.lists(st.integers(-10_000, 10_000), min_size=5, max_size=60),
    st.floats(0.01, 100.0),
    st.floats(-1000.0, 1000.0),
)
def test_trend_is_invariant_to_positive_affine_maps_and_flips_under_negation(ys, a, b):
    y = np.array(ys) / 100.0
    k = end_trend(y)
    if abs(abs(k.relative_change) - 0.02) < 1e-6:  # on the threshold: rounding may flip it
        return
    assert end_trend(a * y + b).kind == k.kind
    flipped = {"falling": "rising", "rising": "falling", "level": "level"}[k.kind]
    assert end_trend(-y).kind == flipped


def test_count_outcome():
    assert count_outcome([True, True, True]) == "yes"
    assert count_outcome([False, False]) == "no"
    assert count_outcome([True, False, True]) == "on 2 of 3 seeds"
    with pytest.raises(InvalidParameterError):
        count_outcome([])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=30))
def test_mean_se_is_the_mean_and_the_standard_error_of_the_mean(xs):
    m, se = mean_se(xs)
    assert m == pytest.approx(statistics.fmean(xs), rel=1e-9, abs=1e-6)
    assert se == pytest.approx(statistics.stdev(xs) / math.sqrt(len(xs)), rel=1e-7, abs=1e-6)
    # Non-finite entries count unless dropped; one value has no standard error; none has neither.
    assert math.isnan(mean_se([*xs, math.nan])[0])
    assert mean_se([*xs, math.inf, math.nan], finite_only=True) == (m, se)
    assert mean_se(xs[:1])[0] == xs[0] and math.isnan(mean_se(xs[:1])[1])
    assert all(math.isnan(v) for v in mean_se([math.nan], finite_only=True))


def test_plus_minus_formats_a_table_cell():
    assert plus_minus(12.345, 0.678, 1) == "12.3 ± 0.7"
    assert plus_minus(12.345, float("nan"), 2) == "12.35"  # no standard error: the mean alone
    assert plus_minus(float("nan"), 1.0) == "-"
