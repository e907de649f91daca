"""`hioc reproduce nav2d` (paper 000, Sec. 5.1): the quick config runs and its outputs hold facts."""

from __future__ import annotations

import json

import numpy as np
import pytest

import hioc
from hioc.experiments import nav2d
from hioc.runs.protocol import RunResult
from hioc.worlds.nav2d import nav2d_world


@pytest.fixture(scope="module")
def quick_result(quick_run):
    result = quick_run("reproduce", "nav2d")  # shared with tests/test_runs.py
    assert result.config == nav2d.Config.quick()
    return result


def test_quick_run_writes_results_and_figures(quick_result, quick_written):
    config = quick_result.config
    assert isinstance(quick_result, RunResult)
    _, out, paths = quick_written("reproduce", "nav2d")  # shared with tests/test_runs.py
    names = {p.name for p in paths}
    assert {
        "results.json",
        "results.md",
        "fig2_examples.png",
        "fig2_cost_maps.png",
        "fig2_nll.png",
        "fig2_surrogates.png",
        "nll_adaptive_eg.png",
        "fig2_seeds.png",
    } <= names
    for p in paths:
        assert p.stat().st_size > 0
    data = json.loads((out / "results.json").read_text())
    assert [s["seed"] for s in data["seeds"]] == config.seeds and len(config.seeds) >= 3
    md = (out / "results.md").read_text()
    assert "Algorithm 1 as we read it" in md and "algorithm1" not in md
    for proto in nav2d.PROTOCOLS:
        verdicts = data["summary"]["protocols"][proto]["verdicts"]
        assert all(v["rule"] and v["outcome"] for v in verdicts)
        for seed in data["seeds"]:
            runs = seed["runs"][proto]
            assert set(runs) == set(nav2d.METHODS)
            assert all(len(r["nll"]) == len(r["objective"]) for r in runs.values())
    for summary in data["summary"]["protocols"]["algorithm1"]["per_seed"]:
        # The order we find, h <= l~ <= l <= replacement, at every recorded iterate of every run.
        assert summary["order_h_le_softbackup_le_nll_le_replacement"] is True


def test_direct_run_records_the_true_nll_of_every_iterate(quick_result):
    for runs in quick_result.runs:
        for proto in nav2d.PROTOCOLS:
            direct = runs[proto]["direct"]
            assert direct["nll"] == direct["objective"]  # the objective IS the NLL
        # The adaptive run backtracks on the NLL: it never rises and improves.
        nll = np.asarray(runs["adaptive"]["direct"]["nll"])
        assert np.all(np.diff(nll) <= 1e-9) and nll[-1] < nll[0]
        # The fixed-step run takes every one of its max_iter steps.
        assert len(runs["algorithm1"]["direct"]["nll"]) == quick_result.config.max_iter + 1


def test_tracked_values_are_the_objectives_at_the_recorded_iterates(quick_result):
    """The callback's records equal the objectives re-evaluated at the run's final weights."""
    world = quick_result.worlds[0]
    data = hioc.DecisionSet([hioc.Demonstration(world.graph, p) for p in world.examples])
    for m in nav2d.METHODS:
        run = quick_result.runs[0]["algorithm1"][m]
        b = run["bounds"]
        assert b["iteration"][-1] == run["iterations"]  # the last iterate is always recorded
        w = run["weights"]
        assert b["direct"][-1] == pytest.approx(hioc.gibbs_nll(data, w)[0], rel=1e-12)
        for s in nav2d.SURROGATES:
            assert b[s][-1] == pytest.approx(nav2d.OBJECTIVES[s](data, w)[0], rel=1e-12)
        # best_weights is the iterate with the lowest NLL
        best = run["best_weights"]
        assert hioc.gibbs_nll(data, best)[0] == pytest.approx(min(run["nll"]), rel=1e-12)


def test_fixed_step_run_is_algorithm_1_literally():
    """Three steps of w <- w * exp(-alpha * grad) by hand give the experiment's iterates."""
    config = nav2d.Config(size=12, max_iter=3, n_seeds=3, record_every=1)
    world = nav2d.build_world(config)
    data = hioc.DecisionSet([hioc.Demonstration(world.graph, p) for p in world.examples])
    out = nav2d._optimise(data, "soft_backup", "algorithm1", config)
    w = np.ones(data.n_weights)
    nll = []
    for _ in range(config.max_iter + 1):
        nll.append(hioc.gibbs_nll(data, w)[0])
        _, grad = nav2d.OBJECTIVES["soft_backup"](data, w)
        w_last, w = w, w * np.exp(-config.fixed_step * grad)
    np.testing.assert_allclose(out["nll"], nll, rtol=1e-12)
    np.testing.assert_allclose(out["weights"], w_last, rtol=1e-12)


def test_world_matches_the_paper_setup():
    config = nav2d.Config.quick()
    world = nav2d.build_world(config)
    assert len(world.examples) == 10
    assert world.cell_features.shape[-1] == 14 + 1
    assert np.all(world.cell_features[..., -1] == 1.0)  # the constant feature
    # One start and one goal, several distinct routes, each a valid path ending at the goal.
    assert {int(p[0]) for p in world.examples} == {world.start}
    assert {int(p[-1]) for p in world.examples} == {world.goal}
    assert len({tuple(p.tolist()) for p in world.examples}) >= 5
    for p in world.examples:  # consecutive cells are grid neighbours, never an obstacle
        rc = world.graph.positions[p]
        assert np.all(np.abs(np.diff(rc, axis=0)).max(axis=1) == 1)
        assert not world.blocked[rc[:, 0].astype(int), rc[:, 1].astype(int)].any()
    # Routes pass on both sides of the obstacle.
    n = config.size
    sides = set()
    for p in world.examples:
        rc = world.graph.positions[p]
        sides.add(bool(np.any(rc[:, 0] + rc[:, 1] < n - 1 - n * 0.25)))
    assert sides == {True, False}


def test_world_is_seeded_and_validated():
    a = nav2d_world(16, rng=np.random.default_rng(4))
    b = nav2d_world(16, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a.centres, b.centres)
    assert all(np.array_equal(x, y) for x, y in zip(a.examples, b.examples, strict=True))
    with pytest.raises(hioc.InvalidParameterError, match="'size' parameter of nav2d_world"):
        nav2d_world(4, rng=np.random.default_rng(0))
