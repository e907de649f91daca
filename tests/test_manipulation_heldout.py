"""hioc reproduce manipulation-heldout: the held-out comparison and its diagnostics (issue 14)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hioc.errors import InvalidParameterError
from hioc.estimators.manipulation import scene_objective
from hioc.experiments.manipulation_data import make_demonstrations
from hioc.experiments.manipulation_heldout import Config, HeldoutResult, markdown, run
from hioc.experiments.manipulation_heldout_checks import expected_mean, node_measure
from hioc.worlds.arm import evaluate_trajectory
from hioc.worlds.arm.demonstrators import USERS, demonstrate
from hioc.worlds.arm.learning import scene_graph
from hioc.worlds.arm.learning_scenes import make_learning_scene


def test_config_names_the_bad_value():
    with pytest.raises(InvalidParameterError, match="'tasks' field .* names 'lapto'"):
        Config(tasks="laptop,lapto")
    with pytest.raises(InvalidParameterError, match="n_scenes"):
        Config(n_scenes=5)
    with pytest.raises(InvalidParameterError, match="l2_grid"):
        Config(l2_grid="0.1,x")


def test_quick_result_is_consistent(quick_run):
    result = quick_run("reproduce", "manipulation-heldout")
    (task,) = result.tasks
    assert task["n_train"] + task["n_test"] == result.config.n_scenes
    (size,) = task["sizes"]
    held = size["heldout"]
    diff = np.asarray(held["per_scene"])
    assert diff.size == task["n_test"]
    # The paired difference is the difference of the two models' means, and the wins count it.
    assert held["difference"][0] == pytest.approx(held["model"][0] - held["constant"][0])
    assert held["model_wins"] == int(np.sum(diff > 0))
    # Every test demonstration belongs to exactly one user.
    assert sum(u["n"] for u in size["per_user"].values()) == task["n_test"]
    # Projected paths run from the start node to the goal node: at least two nodes.
    assert size["projected_nodes"][0] >= 2
    assert "| laptop | 300 |" in result.to_markdown()


@pytest.mark.parametrize("task", ["approach_right", "approach_left", "move_can", "laptop"])
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**16), bend=st.floats(-0.4, 0.4))
def test_node_measure_averages_to_the_task_metric(task, seed, bend):
    # The node measure of the preference check is the per-point quantity behind the task's
    # Table 1 column: its mean over a trajectory is evaluate_trajectory's number.
    ts = make_learning_scene(task, seed=seed)
    q = ts.straight_line(25)
    q = q + bend * np.sin(np.linspace(0.0, np.pi, len(q)))[:, None]
    m = evaluate_trajectory(ts, q)
    want = {"move_can": m.normal_deviation_deg, "laptop": m.above_electronics_pct}.get(
        task, m.wrong_side_pct
    )
    assert node_measure(task, ts, q).mean() == pytest.approx(want, rel=1e-12, abs=1e-9)


def test_expected_mean_is_the_ratio_of_expected_feature_counts(tmp_path):
    # With values = the indicator of one feature column, the visit-weighted mean is that
    # feature's expected count over the constant feature's (every entered node has it once);
    # the expected counts are demonstrated counts minus the MaxEnt gradient.
    rng = np.random.default_rng(3)
    ts = make_learning_scene("move_can", seed=3)
    demo = demonstrate(ts, USERS[0], rng, max_iter=3)
    sg = scene_graph(ts, [demo], tmp_path / "s", n_nodes=300, k=6, rng=rng)
    w = rng.uniform(0.5, 1.5, sg.n_features)
    _, grad, _ = scene_objective(w, sg)
    _, columns = sg.load()
    expected = sg.demo_features(columns) - grad
    for j in rng.choice(sg.n_features - 1, 5, replace=False):
        values = (columns == j).any(axis=1).astype(float)
        assert expected_mean(sg, w, values) == pytest.approx(
            expected[j] / expected[-1], rel=1e-8, abs=1e-12
        )
    assert expected_mean(sg, w, np.full(sg.n_nodes, 2.5)) == pytest.approx(2.5, rel=1e-12)


def test_kept_demonstrations_are_the_drawn_ones(tmp_path):
    # A folder reopens the same scenes and demonstrations and leaves the random stream where
    # drawing them would have.
    def draw(folder):
        rng = np.random.default_rng([0, 2])
        scenes, demos = make_demonstrations("move_can", 2, rng, demo_iter=2, folder=folder)
        return scenes, demos, rng.random()

    plain = draw(None)
    first, again = draw(tmp_path), draw(tmp_path)
    assert len(list(tmp_path.glob("demonstrations-move_can-*.pkl"))) == 1
    for got in (first, again):
        assert got[2] == plain[2]
        for a, b in zip(got[1], plain[1], strict=True):
            np.testing.assert_array_equal(a.q, b.q)
            assert a.user == b.user
        np.testing.assert_array_equal(got[0][1].start, plain[0][1].start)
    other = np.random.default_rng([0, 3])
    make_demonstrations("move_can", 2, other, demo_iter=2, folder=tmp_path)
    assert len(list(tmp_path.glob("demonstrations-move_can-*.pkl"))) == 2


def test_quick_preference_check_is_consistent(quick_run):
    result = quick_run("reproduce", "manipulation-heldout")
    (task,) = result.tasks
    (size,) = task["sizes"]
    for part, n in (("train", task["n_train"]), ("test", task["n_test"])):
        p = size["preference"][part]
        assert p["n"] == n
        for name in ("constant model", "learned model"):
            assert p[f"projection - {name}"][0] == pytest.approx(p["projection"][0] - p[name][0])
            assert 0 <= p[f"scenes below {name}"] <= n
            assert 0.0 <= p[name][0] <= 100.0  # laptop: a share of nodes, in per cent
    assert "Does the projected data carry" in result.to_markdown()


def test_fixed_settings_reach_both_models():
    # Without a grid there is no cross-validation: each model gets the strength it was given,
    # and the report says so.
    config = dataclasses.replace(Config.quick(), tasks="move_can", l2=1.0, l2_constant=0.01,
                                 spare_constant=True)  # fmt: skip
    (task,) = run(config, progress=False).tasks
    held = task["sizes"][0]["heldout"]
    assert (held["l2"], held["spares_constant"], held["l2_constant"]) == (1.0, True, 0.01)
    assert held["cv"] is None
    assert "no cross-validation: l2 = 1 for the learned model, sparing" in markdown(
        HeldoutResult(config, [task])
    )
