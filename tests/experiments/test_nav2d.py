"""`hioc reproduce nav2d` (paper 000, Sec. 5.1): the quick config runs and writes its outputs."""

from __future__ import annotations

import json

import numpy as np

from hioc.experiments import nav2d
from hioc.runs.protocol import RunResult


def test_quick_run_writes_results_and_four_panels(tmp_path):
    config = nav2d.Config.quick()
    result = nav2d.run(config, progress=False)
    assert isinstance(result, RunResult)
    paths = result.write(tmp_path)
    names = {p.name for p in paths}
    assert {"results.json", "results.md"} <= names
    panels = {
        "fig2_examples.png",
        "fig2_cost_direct.png",
        "fig2_cost_soft_backup.png",
        "fig2_nll.png",
    }
    assert panels <= names
    for p in paths:
        assert p.stat().st_size > 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert set(data["runs"]) == {"algorithm1", "adaptive"}
    md = (tmp_path / "results.md").read_text()
    assert "paper's claim" in md and "soft backup" in md
    for proto, runs in data["runs"].items():
        assert set(runs) == set(nav2d.METHODS)
        summary = data["summary"]["protocols"][proto]
        # Facts the run must show whatever the numbers: the bound order h <= l~ <= l <=
        # replacement held at every iterate, and every curve has one value per iteration.
        assert summary["order_h_le_softbackup_le_nll_le_replacement"] is True
        assert all(len(r["nll"]) == len(r["objective"]) for r in runs.values())
    # The adaptive EG backtracks on the NLL: the direct curve never rises and improves.
    direct = np.asarray(data["runs"]["adaptive"]["direct"]["nll"])
    assert np.all(np.diff(direct) <= 1e-9) and direct[-1] < direct[0]
    assert len(data["runs"]["algorithm1"]["direct"]["nll"]) == config.n_iter + 1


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
    # Routes pass on both sides of the obstacle.
    n = config.size
    sides = set()
    for p in world.examples:
        rc = world.graph.positions[p]
        sides.add(bool(np.any(rc[:, 0] + rc[:, 1] < n - 1 - n * 0.25)))
    assert sides == {True, False}


def test_adaptive_run_pairs_each_history_record_with_its_accepted_iterate(monkeypatch):
    """A rejected trial whose loss equals the next accepted one must not be taken for it.

    The fake objective's second evaluation has the loss 3 but a NaN gradient (EG rejects it as
    infinite); the third, also 3, is accepted; the fourth, 3 again, is accepted and stops (tol 0).
    """
    from hioc.gibbs import DecisionSet
    from hioc.graph import Demonstration

    config = nav2d.Config.quick()
    world = nav2d.build_world(config)
    data = DecisionSet([Demonstration(world.graph, p) for p in world.examples])
    seen: list[np.ndarray] = []

    def fake(data_, w):
        seen.append(w.copy())
        loss = 5.0 if len(seen) == 1 else 3.0
        grad = np.full(w.size, np.nan) if len(seen) == 2 else np.full(w.size, 0.1)
        return loss, grad

    monkeypatch.setitem(nav2d._OBJECTIVES, "fake", fake)
    out = nav2d._optimise_and_track(data, "fake", config, progress=False)
    assert out["objective"] == [5.0, 3.0, 3.0]
    assert len(out["iterates"]) == 3
    for got, want in zip(out["iterates"], [seen[0], seen[2], seen[3]], strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(out["iterates"][-1], out["weights"])
