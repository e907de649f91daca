"""Scene generators honour their task's constraints; metrics on hand-made trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hioc.errors import InvalidDemonstrationError, InvalidParameterError
from hioc.worlds.arm import Box, Scene, forward_kinematics, inverse_kinematics, wam
from hioc.worlds.arm.tasks import (
    TASKS,
    TaskScene,
    TrajectoryMetrics,
    evaluate_trajectory,
    interpolate,
    make_task_scene,
    summarize,
)


def _hand(ts: TaskScene, q: np.ndarray) -> np.ndarray:
    return forward_kinematics(ts.arm, q)[:, -1]


@pytest.fixture(scope="module", params=["wam", "panda"])
def scenes(request) -> dict[str, TaskScene]:
    return {task: make_task_scene(task, request.param, seed=3) for task in TASKS}


def test_generator_is_seeded():
    a = make_task_scene("laptop", "wam", seed=7)
    b = make_task_scene("laptop", "wam", rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.start, b.start)
    np.testing.assert_array_equal(a.goal, b.goal)
    assert [o.center.tolist() for o in a.scene.objects] == [
        o.center.tolist() for o in b.scene.objects
    ]
    c = make_task_scene("laptop", "wam", seed=8)
    assert not np.array_equal(a.start, c.start)


def test_start_and_goal_are_valid(scenes):
    for ts in scenes.values():
        arm = ts.arm
        for q in (ts.start, ts.goal):
            assert np.all((q >= arm.lower) & (q <= arm.upper))
        # TaskScene re-checks clearance on construction; building it again must not raise
        TaskScene(ts.task, ts.scene, ts.start, ts.goal, ts.margin)


@pytest.mark.parametrize("task", ["approach_right", "approach_left"])
def test_approach_starts_on_the_wrong_side_and_ends_on_the_right_one(scenes, task):
    ts = scenes[task]
    t = ts.scene.target_box.center
    sign = -1 if ts.task.side == "right" else 1  # the robot's right is -y
    start_dy = _hand(ts, ts.start[None])[0, 1, 3] - t[1]
    goal_dy = _hand(ts, ts.goal[None])[0, 1, 3] - t[1]
    assert np.sign(start_dy) == -sign and np.sign(goal_dy) == sign
    m = evaluate_trajectory(ts, ts.straight_line(40))
    assert 0 < m.wrong_side_pct < 100


@pytest.mark.parametrize("task", ["move_can", "laptop"])
def test_carry_tasks_start_and_end_upright(scenes, task):
    ts = scenes[task]
    for q in (ts.start, ts.goal):
        axis = _hand(ts, q[None])[0, :3, :3] @ ts.arm.tool_axis
        assert np.degrees(np.arccos(np.clip(-axis[2], -1, 1))) < 2.0


def test_laptop_lies_under_the_straight_path(scenes):
    ts = scenes["laptop"]
    assert any(o.electronic for o in ts.scene.objects)
    m = evaluate_trajectory(ts, ts.straight_line(60))
    assert m.above_electronics_pct > 0 and not m.completes_task


def test_metrics_of_a_trajectory_standing_at_the_goal(scenes):
    ts = scenes["approach_right"]
    traj = np.repeat(ts.goal[None], 8, axis=0)
    m = evaluate_trajectory(ts, traj)
    assert m.in_collision_pct == 0 and m.collision_free
    assert m.wrong_side_pct == 0 and m.final_correct_side == 1
    assert m.reaches_goal and m.completes_task and m.success
    assert m.max_tilt_deg == pytest.approx(0, abs=1e-6)


def test_metrics_count_points_by_hand():
    """A hand-made scene: the arm sweeps its hand over a laptop and into a box."""
    arm = wam()
    laptop = Box(np.array([0.6, 0.0, 0.0125]), np.array([0.33, 0.23, 0.025]), electronic=True)
    wall = Box(np.array([0.6, -0.4, 0.2]), np.array([0.1, 0.1, 0.4]))
    scene = Scene(arm, (laptop, wall), target=1)
    # hand positions: 2 away from everything, 3 above the laptop, then 1 inside the wall
    points = [[0.4, 0.4, 0.3]] * 2 + [[0.6, 0.0, 0.3]] * 3 + [[0.6, -0.4, 0.2]]
    ik = inverse_kinematics(arm, np.array(points), axes=[0, 0, -1], rng=np.random.default_rng(0))
    assert ik.success.all()
    ts = TaskScene(TASKS["laptop"], scene, ik.q[0], ik.q[2], margin=0.0)
    m = evaluate_trajectory(ts, ik.q)
    assert m.above_electronics_pct == pytest.approx(100 * 3 / 6)
    assert m.in_collision_pct == pytest.approx(100 * 1 / 6)
    assert m.normal_deviation_deg == pytest.approx(0, abs=0.1)
    assert not m.collision_free and not m.completes_task and not m.success
    assert np.isnan(m.wrong_side_pct)


def test_completes_task_uses_the_reference_thresholds(scenes):
    ts = scenes["move_can"]
    traj = ts.straight_line(30)
    m = evaluate_trajectory(ts, traj)
    stricter = TrajectoryMetrics(**{**m.to_dict(), "max_tilt_deg": m.max_tilt_deg / 2 - 1e-6})
    assert not evaluate_trajectory(ts, traj, reference=stricter).completes_task
    assert evaluate_trajectory(ts, traj, max_tilt_deg=180.0).completes_task == m.reaches_goal


def test_summarize_rates_and_standard_errors():
    def metric(collide: bool, done: bool, dev: float) -> TrajectoryMetrics:
        return TrajectoryMetrics(
            10.0 * collide, float("nan"), dev, 0.0, float("nan"), 0.0, True, not collide, done,
            (not collide) and done,
        )  # fmt: skip

    s = summarize([metric(False, True, 4.0), metric(True, True, 6.0), metric(False, False, 8.0)])
    assert s["collision_free_pct"] == pytest.approx(200 / 3)
    assert s["completes_task_pct"] == pytest.approx(200 / 3)
    assert s["success_pct"] == pytest.approx(100 / 3)
    assert s["normal_deviation_deg"] == pytest.approx(6.0)
    assert s["normal_deviation_deg_se"] == pytest.approx(2.0 / np.sqrt(3))
    assert np.isnan(s["wrong_side_pct"])


def test_interpolate_keeps_endpoints_and_spacing():
    w = np.array([[0.0] * 7, [1.0] * 7, [1.0] * 6 + [3.0]])
    out = interpolate(w, 11)
    np.testing.assert_allclose(out[0], w[0])
    np.testing.assert_allclose(out[-1], w[-1])
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    np.testing.assert_allclose(steps, steps[0], rtol=1e-9, atol=0.3)  # corner cut at most once


def test_bad_trajectories_and_configurations_are_rejected(scenes):
    ts = scenes["approach_left"]
    with pytest.raises(InvalidDemonstrationError, match=r"shape \(T, 7\).*got shape \(5, 6\)"):
        evaluate_trajectory(ts, np.zeros((5, 6)))
    with pytest.raises(InvalidDemonstrationError, match=r"T >= 2 points; got shape \(7,\)"):
        evaluate_trajectory(ts, np.zeros(7))
    bad = ts.straight_line(5)
    bad[3, 2] = np.nan
    with pytest.raises(InvalidDemonstrationError, match=r"NaN or inf .*point 3"):
        evaluate_trajectory(ts, bad)
    with pytest.raises(InvalidParameterError, match="'side_fraction' parameter"):
        evaluate_trajectory(ts, ts.straight_line(5), side_fraction=2.0)
    far = ts.start.copy()
    far[0] = 10.0
    with pytest.raises(InvalidParameterError, match=r"start of arm .* outside its limits"):
        TaskScene(ts.task, ts.scene, far, ts.goal)
    # a goal with the hand inside the target object
    t = ts.scene.target_box.center
    inside = inverse_kinematics(ts.arm, t, rng=np.random.default_rng(0)).q[0]
    with pytest.raises(InvalidParameterError, match=r"goal configuration .* is in collision"):
        TaskScene(ts.task, ts.scene, ts.start, inside)
    with pytest.raises(InvalidParameterError, match="'task' parameter of make_task_scene"):
        make_task_scene("juggle")
    with pytest.raises(InvalidParameterError, match="Unknown arm 'ur5'"):
        make_task_scene("laptop", "ur5")


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 6),
    st.integers(1, 7),
    st.integers(2, 12),
    st.floats(-280, 300),
    st.integers(0, 2**31 - 1),
)
def test_interpolate_is_scale_equivariant_and_finite_for_any_finite_path(
    w, n, n_points, log10, seed
):
    # Resampling by arc length commutes with scaling the path by a power of two, exactly, from
    # sub-radian paths to paths near the float range (a plain norm of the steps overflows at 1e154).
    rng = np.random.default_rng(seed)
    base = rng.uniform(-1.0, 1.0, size=(w, n))
    factor = float(np.ldexp(1.0, int(log10 * 3.32)))
    out = interpolate(base * factor, n_points)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out, interpolate(base, n_points) * factor)
    np.testing.assert_array_equal(out[[0, -1]], (base * factor)[[0, -1]])
