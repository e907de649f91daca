"""``hioc reproduce layered`` (paper 001, Table 1): invariants of its quick run, its cache, its config."""

from __future__ import annotations

import dataclasses
import pickle
import shutil

import numpy as np
import pytest

from hioc.errors import InvalidParameterError
from hioc.experiments import layered
from hioc.experiments.layered_report import PAPER_TABLE1, rows, verdicts


@pytest.fixture(scope="module")
def result(quick_run):
    return quick_run("reproduce", "layered")


def test_rates_are_consistent_per_trial(result):
    for task in result.tasks:
        for trial in task["trials"]:
            for kind in ("test", "random"):
                for s in trial[kind]["summary"].values():
                    cf, ct, ok = s["collision_free_pct"], s["completes_task_pct"], s["success_pct"]
                    assert 0 <= ok <= min(cf, ct) <= 100
                    assert ok >= cf + ct - 100 - 1e-9  # success = collision-free and completes


def test_rejection_never_loses_to_its_own_fallback_on_random_scenes(result):
    # On random scenes the criteria are the a-priori ones the rejection uses, so choosing the first
    # candidate that meets them succeeds whenever the fallback (first candidate) would.
    for task in result.tasks:
        for trial in task["trials"]:
            s = trial["random"]["summary"]
            mean = s["LQR mean of the least-cost path"]
            assert s[layered.WITH_LQR]["success_pct"] >= mean["success_pct"]
            assert (
                s[layered.WITHOUT_LQR]["success_pct"] >= s["least-cost graph path"]["success_pct"]
            )


def test_rows_carry_every_method_and_the_papers_numbers(result):
    out = rows(result)
    keys = {(r["task"], r["set"], r["method"]) for r in out}
    for task in result.tasks:
        for method in layered.METHODS:
            assert (task["task"], "test", method) in keys and (
                task["task"],
                "random",
                method,
            ) in keys
    for r in out:
        if r["method"] == layered.WITH_LQR and r["task"] in PAPER_TABLE1:
            paper = PAPER_TABLE1[r["task"]][r["set"]]
            assert (r["paper_collision_free_pct"], r["paper_completes_task_pct"]) == paper[:2]
            assert r["paper_success_pct"] == paper[2]
        trials = next(t for t in result.tasks if t["task"] == r["task"])["trials"]
        per_trial = [t[r["set"]]["summary"][r["method"]]["success_pct"] for t in trials]
        assert np.isclose(r["success_pct"], np.mean(per_trial))
    assert all(v.outcome in ("yes", "no", "tie") for v in verdicts(result))


def test_cache_reuses_a_matching_key_and_rebuilds_otherwise(tmp_path):
    calls = []

    def build():
        calls.append(1)
        return {"value": len(calls)}

    path = tmp_path / "x" / "thing.pkl"
    assert layered._cached(path, {"a": 1}, build) == {"value": 1}
    assert layered._cached(path, {"a": 1}, build) == {"value": 1}
    assert layered._cached(path, {"a": 2}, build) == {"value": 2}
    path.write_bytes(b"not a pickle")
    assert layered._cached(path, {"a": 2}, build) == {"value": 3}
    assert len(calls) == 3


def test_config_refuses_bad_values():
    with pytest.raises(InvalidParameterError, match="laptopp"):
        layered.Config(tasks="move_can,laptopp")
    with pytest.raises(InvalidParameterError, match="lqr_paths"):
        layered.Config(lqr_paths="demo")
    with pytest.raises(InvalidParameterError, match="n_scenes"):
        layered.Config(n_scenes=2)
    assert layered.Config(horizon=20, duration=2.0).dt == pytest.approx(0.1)


def test_prepare_builds_everything_a_run_then_reuses(tmp_path, monkeypatch):
    config = layered.Config(tasks="move_can", n_scenes=3, n_trials=1, n_random=1, n_nodes=150, k=6,
                            n_paths=1, n_lqr_samples=1, max_iter=2, lqr_max_iter=3, demo_iter=3,
                            folder=str(tmp_path))  # fmt: skip
    layered.prepare(config, progress=False)
    assert (tmp_path / "move_can" / "data.pkl").exists()
    assert (tmp_path / "move_can" / "trial0" / "random.pkl").exists()

    def refuse(*args, **kwargs):
        raise AssertionError("a prepared folder was built again")

    monkeypatch.setattr(layered, "build_scene_graphs", refuse)
    monkeypatch.setattr(layered, "make_demonstrations", refuse)
    out = layered.run(config, progress=False)
    assert [t["task"] for t in out.tasks] == ["move_can"]
    assert out.tasks[0]["trials"][0]["n_test"] == 1
    # Another roadmap size builds new graphs around the same demonstrations (kept apart).
    monkeypatch.undo()
    monkeypatch.setattr(layered, "make_demonstrations", refuse)
    bigger = dataclasses.replace(config, n_nodes=160, folder=str(tmp_path / "bigger"))
    (tmp_path / "bigger" / "move_can").mkdir(parents=True)
    shutil.copy(tmp_path / "move_can" / "demos.pkl", tmp_path / "bigger" / "move_can")
    layered.prepare(bigger, progress=False)
    data = tmp_path / "bigger" / "move_can" / "data.pkl"
    _, (_, demos, graphs) = pickle.loads(data.read_bytes())
    assert [g.n_nodes for g in graphs] == [160] * 3
    _, (_, demos0, _) = pickle.loads((tmp_path / "move_can" / "data.pkl").read_bytes())
    assert all(np.array_equal(a.q, b.q) for a, b in zip(demos, demos0, strict=True))


def test_prepare_needs_a_folder():
    with pytest.raises(InvalidParameterError, match="folder"):
        layered.prepare(layered.Config(tasks="move_can"))


def test_the_layered_run_on_an_executor_is_the_serial_run(tmp_path):
    """Paper 001's pipeline with every scene a task on an executor (demonstrations, graphs, the
    graph-layer fit, the evaluations): the same graphs, fits and scene scores. Threads here; the
    manipulation run's test in tests/test_distributed.py ships the same kinds of task to worker
    processes."""
    from concurrent.futures import ThreadPoolExecutor

    base = dataclasses.replace(layered.Config.quick(), n_scenes=4, n_trials=2, n_random=2,
                               n_nodes=300, k=6, n_paths=2, n_lqr_samples=3)  # fmt: skip
    serial = layered.run_task("move_can", base, tmp_path / "a")
    with ThreadPoolExecutor(2) as pool:
        pooled = layered.run_task("move_can", base, tmp_path / "b", executor=pool)
    for a, b in zip(serial["trials"], pooled["trials"], strict=True):
        np.testing.assert_equal(b["test"], a["test"])
        np.testing.assert_equal(b["random"], a["random"])
        assert b["graph_fit"] == a["graph_fit"]
