"""The MCE IOC estimator: exact objective gradient, maximum likelihood on sampled demonstrations,
recovery of the rewards that generated them, and sampling that follows the MCE policy."""

from __future__ import annotations

import numpy as np
import pytest

import hioc
from hioc.errors import DivergenceError, InvalidDemonstrationError, InvalidParameterError
from hioc.estimators.mce import MCEIOC, mce_objective
from hioc.mdp import (
    MDPTrajectory,
    TabularMDP,
    mce_occupancy,
    mce_values,
    sample_trajectories,
    slippery_grid,
)


def grid_demos(seed=0, n=300, size=8, horizon=10, discount=1.0):
    rng = np.random.default_rng(seed)
    mdp = slippery_grid(size, size, slip=0.2, patch=1, horizon=horizon, discount=discount,
                        start="uniform", rng=rng)  # fmt: skip
    w = np.array([0.0, -1.0, -2.0, 0.5, 0.0])
    demos = sample_trajectories(mdp, mce_values(mdp, mdp.rewards(w)), n, rng)
    return mdp, w, demos


def small_contract_data():
    """For tests/test_estimator_contract.py: a small dataset MCEIOC's fit accepts."""
    return grid_demos(seed=1, n=40, size=5, horizon=6)[2]


def test_slippery_grid_is_a_stochastic_gridworld():
    mdp = slippery_grid(3, 4, slip=0.2, rng=np.random.default_rng(0))
    P = mdp.dense()
    assert mdp.n_states == 12 and mdp.n_actions == 5 and mdp.n_transitions == 12 * 5 * 5
    np.testing.assert_allclose(P.sum(axis=2), 1.0)
    # from the centre-left cell (row 1, col 1 = state 5): "right" reaches state 6 with 0.8 + 0
    assert P[5, 4, 6] == pytest.approx(0.8)
    assert P[5, 4, 5] == pytest.approx(0.05)  # slips to "stay"
    # corner 0: "up" is off the grid, stays with 0.8 + slips up/left (0.05 + 0.05) ... = 0.85 + 0.05
    assert P[0, 1, 0] == pytest.approx(0.8 + 0.05 + 0.05)
    assert slippery_grid(3, 4, slip=0.0, rng=np.random.default_rng(0)).n_transitions == 60


def test_samples_follow_the_policy():
    """Empirical visit counts of many sampled episodes converge to the occupancy measure."""
    rng = np.random.default_rng(3)
    mdp = slippery_grid(4, 4, slip=0.3, patch=1, horizon=6, start="uniform", rng=rng)
    values = mce_values(mdp, mdp.rewards(rng.normal(size=5)))
    demos = sample_trajectories(mdp, values, 20000, rng)
    counts = np.zeros((16, 5))
    for d in demos:
        np.add.at(counts, (d.states[:-1], d.actions), 1.0)
    occ = mce_occupancy(mdp, values).state_action
    # 4 standard errors of a Poisson-like count per cell
    se = np.sqrt(occ / 20000) + 1e-3
    assert np.all(np.abs(counts / 20000 - occ) < 4 * se)


@pytest.mark.parametrize(("horizon", "discount"), [(8, 1.0), (8, 0.9), (None, 0.8)])
def test_objective_gradient_matches_finite_differences(horizon, discount):
    mdp, _, demos = grid_demos(seed=2, n=20, size=5, horizon=horizon or 8, discount=discount)
    if horizon is None:
        mdp2 = mdp.replace(horizon=None)
        demos = [MDPTrajectory(mdp2, d.states, d.actions) for d in demos]
    w = np.array([0.3, -0.5, 0.2, 0.1, -0.2])
    loss, grad = mce_objective(w, demos, l2=0.3)
    eps = 1e-6
    fd = [
        (
            mce_objective(w + eps * e, demos, l2=0.3)[0]
            - mce_objective(w - eps * e, demos, l2=0.3)[0]
        )
        / (2 * eps)
        for e in np.eye(5)
    ]
    np.testing.assert_allclose(grad, fd, atol=1e-6)
    ll = hioc.mdp.mce_log_likelihood(demos[0].mdp, demos[0].mdp.rewards(w), demos)
    assert loss == pytest.approx(-ll.mean() + 0.15 * w @ w, rel=1e-12)


def test_fit_is_the_maximum_likelihood_and_recovers_the_rewards():
    mdp, w_true, demos = grid_demos(seed=4, n=600)
    model = MCEIOC(progress=False, tol=1e-10, max_iter=200).fit(demos)
    assert model.converged_
    # the constant feature duplicates the sum of the one-hot terrains: compare differences
    fitted = model.weights_[:4] - model.weights_[0]
    np.testing.assert_allclose(fitted, w_true[:4] - w_true[0], atol=0.25)
    assert model.loss_ <= mce_objective(w_true, demos)[0] + 1e-9  # the MLE beats the truth
    _, grad = mce_objective(model.weights_, demos)
    assert np.abs(grad).max() < 1e-4
    assert model.score(demos) == pytest.approx(-model.loss_, rel=1e-9)
    np.testing.assert_allclose(model.rewards(mdp), mdp.rewards(model.weights_))


def test_fit_over_several_mdps():
    a = grid_demos(seed=5, n=50, size=5, horizon=6)
    b = grid_demos(seed=6, n=50, size=6, horizon=6)
    model = MCEIOC(progress=False, l2=0.01).fit(a[2] + b[2])
    ll = model.log_likelihood(b[2] + a[2])
    np.testing.assert_allclose(ll[:50], model.log_likelihood(b[2]))
    assert model.loss_ == pytest.approx(
        -model.log_likelihood(a[2] + b[2]).mean() + 0.005 * model.weights_ @ model.weights_
    )


def test_errors():
    with pytest.raises(InvalidDemonstrationError, match="MDPTrajectory"):
        MCEIOC(progress=False).fit([hioc.Demonstration])
    with pytest.raises(InvalidDemonstrationError, match="at least one"):
        MCEIOC(progress=False).fit([])
    demos = small_contract_data()
    with pytest.raises(InvalidParameterError, match="'init' parameter of MCEIOC"):
        MCEIOC(init=np.ones(2), progress=False).fit(demos)
    with pytest.raises(InvalidParameterError, match="'l2' parameter of MCEIOC"):
        MCEIOC(l2=-1.0).fit(demos)
    # undiscounted infinite horizon where looping is free: the start point diverges
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = P[0, 1, 1] = 1.0
    mdp = TabularMDP.from_dense(P, terminal=np.array([False, True]), state_features=np.ones((2, 1)))
    with pytest.raises(DivergenceError, match="diverge at the starting weights"):
        MCEIOC(init=1.0, progress=False).fit([MDPTrajectory(mdp, [0, 1], [1])])


@pytest.mark.xdist_group("torch")  # with tests/test_mdp.py's imitation tests: one torch import
def test_torch_example_of_the_docs_runs():
    """docs/mdp.md's torch block (not run by test_docs: torch is optional) fits through mce_gradient."""
    pytest.importorskip("torch")
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "mdp.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", page, re.S)
    torch_block = re.findall(r"```py\n(.*?)```", page, re.S)[0]
    scope: dict = {"__name__": "__doc__"}
    for block in blocks[:2]:  # the record and the estimator examples define grid and demos
        exec(compile(block, "<doc>", "exec"), scope)
    exec(compile(torch_block.replace("print(-ll.mean())", "final = -ll.mean()"), "<doc>", "exec"),
         scope)  # fmt: skip
    first = -hioc.mdp.mce_log_likelihood(scope["grid"], np.zeros(144), scope["demos"]).mean()
    assert scope["final"] < first


@pytest.mark.xdist_group("quick-bench-mdp")  # shares tests/test_runs.py's quick run
def test_bench_quick_agrees_with_its_baseline(quick_run):
    result = quick_run("bench", "mdp")
    rows = [r for r in result.rows if r["part"] == "baseline"]
    assert rows and all(r["max_abs_difference"] < 1e-10 for r in rows)
    fit = next(r for r in result.rows if r["part"] == "fit")
    assert fit["converged"]
    assert {r["pass"] for r in result.rows if r["part"] == "scaling"} == {
        "backward (soft values)",
        "forward (occupancy)",
    }
