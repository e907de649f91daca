"""The optimisers on problems with known minimisers, including an infinite region."""

from __future__ import annotations

import numpy as np
import pytest

import hioc
from hioc.optim import exponentiated_gradient, lbfgs

TARGET = np.array([2.0, 0.5, 3.0])


def quadratic(w):
    r = w - TARGET
    return float(r @ r), 2 * r


def walled(w):
    """The quadratic, but +inf (or divergence) left of w[0] = 1: the minimiser sits inside."""
    if w[0] < 1.0:
        raise hioc.DivergenceError("outside")
    return quadratic(w)


@pytest.mark.parametrize("fun", [quadratic, walled])
def test_both_optimisers_find_the_minimiser(fun):
    for res in (
        lbfgs(fun, np.array([5.0, 5.0, 5.0]), tol=1e-12),
        exponentiated_gradient(fun, np.array([5.0, 5.0, 5.0]), step=0.05, tol=1e-14, max_iter=2000),
    ):
        np.testing.assert_allclose(res.x, TARGET, atol=1e-4)
        assert res.history[0]["iteration"] == 0 and res.history[-1]["loss"] == pytest.approx(
            res.loss
        )


def test_eg_keeps_positive_coordinates_positive_and_signed_ones_free():
    target = np.array([-1.0, 0.0])

    def fun(w):
        r = w - target
        return float(r @ r), 2 * r

    res = exponentiated_gradient(
        fun, np.array([1.0, 1.0]), positive=[False, True], tol=1e-14, max_iter=3000
    )
    assert res.x[0] == pytest.approx(
        -1.0, abs=1e-4
    )  # additive coordinate reaches a negative optimum
    assert 0.0 < res.x[1] < 1e-3  # multiplicative coordinate approaches 0 from above, never crosses


def test_bad_starts_raise():
    with pytest.raises(hioc.InvalidParameterError, match="strictly positive starting weights"):
        exponentiated_gradient(quadratic, np.array([0.0, 1.0, 1.0]))
    with pytest.raises(hioc.DivergenceError, match="infinite at the starting weights"):
        lbfgs(walled, np.array([0.0, 1.0, 1.0]))


def test_eg_validates_its_parameters_and_reports_a_stall():
    with pytest.raises(
        hioc.InvalidParameterError, match="'step' parameter of exponentiated_gradient"
    ):
        exponentiated_gradient(quadratic, np.ones(3), step=-1.0)
    with pytest.raises(hioc.InvalidParameterError, match="'max_iter' parameter"):
        exponentiated_gradient(quadratic, np.ones(3), max_iter=0)

    def kink(w):  # |w - 1|: at w = 1 no step lowers the loss along the (sub)gradient
        return float(np.abs(w - 1.0).sum()), np.sign(w - 1.0) + (w == 1.0)

    res = exponentiated_gradient(kink, np.ones(1), step=0.5, max_iter=5)
    assert not res.converged and "step underflow" in res.message


@pytest.mark.parametrize("which", ["eg", "lbfgs"])
def test_callback_sees_every_recorded_iterate(which):
    seen = []

    def cb(w, record):
        seen.append((w, record["iteration"], record["loss"]))

    if which == "eg":
        res = exponentiated_gradient(quadratic, np.array([5.0, 5.0, 5.0]), step=0.05, callback=cb)
    else:
        res = lbfgs(quadratic, np.array([5.0, 5.0, 5.0]), callback=cb)
    assert [it for _, it, _ in seen] == [h["iteration"] for h in res.history]
    for w, _, loss in seen:  # each reported iterate has the recorded loss
        assert quadratic(w)[0] == pytest.approx(loss)
    np.testing.assert_allclose(seen[-1][0], res.x)


def test_fixed_step_eg_is_algorithm_1_literally():
    """line_search=False: w_{k+1} = w_k * exp(-alpha g(w_k)) for every k, even where the loss rises."""
    step = 0.4  # too large for this quadratic: the loss rises at some steps
    seen = []
    res = exponentiated_gradient(
        quadratic,
        np.array([5.0, 5.0, 5.0]),
        step=step,
        max_iter=12,
        tol=0.0,
        line_search=False,
        callback=lambda w, rec: seen.append(w),
    )
    w = np.array([5.0, 5.0, 5.0])
    want = [w]
    for _ in range(12):
        w = w * np.exp(-np.clip(step * quadratic(w)[1], -50, 50))
        want.append(w)
    assert len(seen) == len(res.history) == 13
    np.testing.assert_allclose(np.array(seen), np.array(want), rtol=1e-12)
    np.testing.assert_allclose(res.x, want[-1], rtol=1e-12)
    losses = [h["loss"] for h in res.history]
    assert any(np.diff(losses) > 0)  # no line search: rises are kept
    assert {h["step"] for h in res.history[1:]} == {step}
    assert not res.converged and res.message == "iteration limit reached"


def test_fixed_step_eg_stops_where_the_loss_becomes_infinite():
    res = exponentiated_gradient(
        walled, np.array([1.5, 1.0, 1.0]), step=5.0, max_iter=50, line_search=False
    )
    assert not res.converged and "infinite" in res.message
    assert np.isfinite(res.loss)


# ------------------------------------------------------- steps into a divergent region, stopping
SHIFT = np.array([1.2, 0.5, 3.0])


def barrier(w):
    """sum sqrt(1 + (w - SHIFT)^2) - 0.1 log(w[0] - 1): rises to +inf at w[0] = 1, infinite (a
    DivergenceError) beyond, like the MaxEnt NLL at the spectral-radius-one boundary. Its gradient
    saturates far from the minimum, so quasi-Newton and large EG steps overshoot into the wall."""
    if w[0] <= 1.0:
        raise hioc.DivergenceError("outside the domain")
    r = w - SHIFT
    s = np.sqrt(1.0 + r * r)
    g = r / s
    g[0] -= 0.1 / (w[0] - 1.0)
    return float(s.sum() - 0.1 * np.log(w[0] - 1.0)), g


def _reference_minimiser():
    """scipy's BFGS from inside the domain, next to the minimum (no step reaches the wall)."""
    from scipy.optimize import minimize

    res = minimize(barrier, np.array([1.5, 0.5, 3.0]), jac=True, method="BFGS", tol=1e-12)
    return res.x


@pytest.mark.parametrize("start", [5.0, 10.0, 30.0])
def test_lbfgs_backs_off_steps_into_the_divergent_region_and_reaches_the_minimum(start):
    ref = _reference_minimiser()
    res = lbfgs(barrier, np.full(3, start), tol=1e-12)
    np.testing.assert_allclose(res.x, ref, atol=1e-6)
    assert res.converged and res.x[0] > 1.0
    assert sum(r["diverged"] for r in res.history) > 0  # the steps did go past the wall
    assert all(np.isfinite(r["loss"]) for r in res.history)


@pytest.mark.parametrize("start", [5.0, 10.0, 30.0])
def test_eg_backs_off_steps_into_the_divergent_region_and_reaches_the_minimum(start):
    ref = _reference_minimiser()
    res = exponentiated_gradient(barrier, np.full(3, start), step=5.0, tol=1e-15, max_iter=5000)
    np.testing.assert_allclose(res.x, ref, atol=1e-5)
    assert res.converged and res.x[0] > 1.0
    assert sum(r["diverged"] for r in res.history) > 0
    assert all(np.isfinite(r["loss"]) for r in res.history)


def test_a_hard_wall_at_the_minimum_never_yields_a_point_outside_the_domain():
    """When the minimum is on a hard wall (no barrier) neither optimiser may cross it."""

    def edge(w):
        if w[0] < 1.0:
            return np.inf, np.full(3, np.nan)
        r = w - SHIFT
        return float(r @ r + w.sum()), 2 * r + 1  # unconstrained minimum w[0] = 0.7 < 1

    for res in (
        lbfgs(edge, np.full(3, 10.0), bounds=[(0.0, None)] * 3, tol=1e-10),
        exponentiated_gradient(edge, np.full(3, 10.0), step=1.0, tol=1e-12, max_iter=3000),
    ):
        assert res.x[0] >= 1.0 and np.isfinite(res.loss)
        assert res.loss < edge(np.full(3, 10.0))[0] / 10
        assert sum(r["diverged"] for r in res.history) > 0


@pytest.mark.parametrize("which", ["eg", "lbfgs"])
@pytest.mark.parametrize("stop_at", [0, 2])
def test_a_callback_returning_true_stops_there(which, stop_at):
    def cb(w, record):
        return record["iteration"] == stop_at

    if which == "eg":
        res = exponentiated_gradient(quadratic, np.full(3, 5.0), step=0.05, callback=cb)
    else:
        res = lbfgs(quadratic, np.full(3, 5.0), callback=cb)
    assert res.stopped and not res.converged and "callback" in res.message
    assert [r["iteration"] for r in res.history] == list(range(stop_at + 1))
    assert res.loss == pytest.approx(res.history[-1]["loss"])


def too_close(w):
    """The quadratic, but its value cannot be computed left of w[0] = 1 (soft values too close to
    divergence there): the minimiser sits inside."""
    if w[0] < 1.0:
        raise hioc.ConvergenceError("soft values too close to divergence to solve")
    return quadratic(w)


def test_a_trial_point_that_cannot_be_computed_is_backed_off_like_divergence():
    # Steps from w[0] = 1.2 towards 2 overshoot below 1 at first (large steps): both optimisers
    # back off those trials, count them, and reach the minimiser (a point with w[0] = 2).
    for res in (
        lbfgs(too_close, np.array([1.2, 5.0, 5.0]), tol=1e-12),
        exponentiated_gradient(too_close, np.array([1.2, 5.0, 5.0]), step=3.0, tol=1e-14,
                               max_iter=2000),
    ):  # fmt: skip
        np.testing.assert_allclose(res.x, TARGET, atol=1e-4)
        assert all(np.isfinite(r["loss"]) for r in res.history)
    assert sum(r["diverged"] for r in res.history) > 0  # the EG steps did land left of the wall


@pytest.mark.parametrize("optimiser", [lbfgs, exponentiated_gradient])
def test_a_start_that_cannot_be_computed_raises_naming_the_weights(optimiser):
    with pytest.raises(hioc.ConvergenceError, match=r"starting weights w0 = \[0.5 1.  1. \]"):
        optimiser(too_close, np.array([0.5, 1.0, 1.0]))
    with pytest.raises(hioc.DivergenceError, match=r"infinite at the starting weights w0 = "):
        optimiser(walled, np.array([0.5, 1.0, 1.0]))
