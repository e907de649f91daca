"""The LQR layer in an arm scene: waypoints of graph paths, LQR training data, samples, rejection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hioc.errors import InvalidDemonstrationError, InvalidParameterError
from hioc.lqr import WaypointLQR, assign_waypoint_times
from hioc.worlds.arm import evaluate_trajectory, make_task_scene
from hioc.worlds.arm.demonstrators import USERS, demonstrate
from hioc.worlds.arm.layered import (
    densify,
    first_success,
    lqr_demonstration,
    lqr_trajectories,
    path_waypoints,
    resample_in_time,
    waypoint_problem,
)
from hioc.worlds.arm.learning_scenes import make_learning_scene


@pytest.fixture(scope="module")
def scenes_and_demos():
    rng = np.random.default_rng(5)
    scenes = [make_learning_scene("move_can", rng=rng) for _ in range(3)]
    return [(ts, demonstrate(ts, USERS[i], rng, max_iter=6).q) for i, ts in enumerate(scenes)]


def test_path_waypoints_are_the_interior_nodes():
    positions = np.arange(30.0).reshape(10, 3)
    w = path_waypoints(positions, np.array([2, 7, 4, 9]))
    assert np.array_equal(w, positions[[7, 4]])
    assert path_waypoints(positions, np.array([0, 9])).shape == (0, 3)
    with pytest.raises(InvalidParameterError, match="at least two"):
        path_waypoints(positions, np.array([3]))
    with pytest.raises(InvalidParameterError, match="outside the roadmap"):
        path_waypoints(positions, np.array([0, 10]))


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 40), st.integers(2, 60), st.integers(0, 2**31 - 1))
def test_resample_in_time_is_exact_on_motions_linear_in_time(n_old, n_new, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=3), rng.normal(size=3)
    q = a + np.linspace(0, 1, n_old)[:, None] * b
    out = resample_in_time(q, n_new)
    assert out.shape == (n_new, 3)
    assert np.allclose(out, a + np.linspace(0, 1, n_new)[:, None] * b)


def test_resample_in_time_refuses_a_single_point():
    with pytest.raises(InvalidDemonstrationError, match="T >= 2"):
        resample_in_time(np.zeros((1, 7)), 10)


def test_waypoint_problem_uses_the_arc_length_times_and_fits_long_paths(scenes_and_demos):
    ts, q = scenes_and_demos[0]
    w = q[5:25:5]
    p = waypoint_problem(ts, w, horizon=29, dt=0.1)
    assert np.array_equal(p.times, assign_waypoint_times(w, ts.start, ts.goal, 29))
    assert np.array_equal(p.start, ts.start) and np.array_equal(p.goal, ts.goal)
    # 28 interior points do not fit a horizon of 10: 9 are kept, evenly along the path, in order.
    long = waypoint_problem(ts, q[1:-1], horizon=10, dt=0.1)
    assert long.waypoints.shape == (9, 7)
    assert np.array_equal(long.waypoints[0], q[1]) and np.array_equal(long.waypoints[-1], q[-2])
    assert np.all(np.diff(long.times) > 0) and long.times[0] >= 1 and long.times[-1] <= 9


def test_lqr_samples_stay_in_the_limits_and_start_at_the_start(scenes_and_demos):
    data = [
        lqr_demonstration(ts, q, q[[8, 16, 24]], horizon=19, dt=0.05) for ts, q in scenes_and_demos
    ]
    assert data[0].trajectory.shape == (20, 7)
    model = WaypointLQR(max_iter=15, progress=False).fit(data)
    ts, q = scenes_and_demos[1]
    problem = waypoint_problem(ts, q[[8, 16, 24]], horizon=19, dt=0.05)
    samples = lqr_trajectories(model, problem, 50, np.random.default_rng(0), ts)
    arm = ts.arm
    assert samples.shape == (50, 20, 7)
    assert np.all(samples >= arm.lower) and np.all(samples <= arm.upper)
    assert np.array_equal(samples[:, 0], np.broadcast_to(ts.start, (50, 7)))
    # Clipping only touches samples that leave the limits: the rest are the model's own samples.
    raw = model.sample(problem, 50, np.random.default_rng(0))
    inside = np.all((raw >= arm.lower) & (raw <= arm.upper), axis=(1, 2))
    assert np.allclose(samples[inside], raw[inside])


def test_first_success_is_the_first_candidate_that_meets_the_criteria():
    ts = make_task_scene("move_can", seed=0)  # its straight line succeeds
    line = ts.straight_line(30)
    short = np.linspace(ts.start, 0.5 * (ts.start + ts.goal), 30)  # stops halfway: fails
    candidates = [short, short, line, short]
    truth = [evaluate_trajectory(ts, c).success for c in candidates]
    assert truth == [False, False, True, False]
    found, scored = first_success(ts, candidates, stop=False)
    assert [m.success for m in scored] == truth and found == 2
    found_stop, scored_stop = first_success(ts, candidates)
    assert found_stop == 2 and len(scored_stop) == 3
    none, scored_none = first_success(ts, [short, short])
    assert none is None and len(scored_none) == 2


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 12), st.floats(0.005, 0.5), st.integers(0, 2**16))
def test_densify_keeps_the_points_and_bounds_every_joint_step(n_points, max_step, seed):
    q = np.random.default_rng(seed).normal(0.0, 0.5, (n_points, 3))
    dense = densify(q, max_step)
    k = (dense.shape[0] - 1) // (n_points - 1)
    assert dense.shape[0] == (n_points - 1) * k + 1
    np.testing.assert_allclose(dense[::k], q, atol=1e-12)  # the original points, in time
    assert np.abs(np.diff(dense, axis=0)).max() <= max_step + 1e-12
    np.testing.assert_array_equal(densify(q, 0.0), q)


def test_dense_check_catches_a_collision_between_two_points():
    """A learning scene whose barrier crosses the straight line: a 4-point trajectory that steps
    over the colliding stretch is collision-free at its own points but not when checked densely."""
    ts = make_learning_scene("move_can", seed=1)
    line = ts.straight_line(60)
    hit = np.array([evaluate_trajectory(ts, line[[i, i]]).in_collision_pct > 0 for i in range(60)])
    assert hit.any() and not hit[0] and not hit[-1]
    first, last = np.flatnonzero(hit)[[0, -1]]
    q = line[[0, first - 1, last + 1, 59]]
    assert evaluate_trajectory(ts, q).collision_free
    found, scored = first_success(ts, [q], max_step=0.02)
    assert found is None and not scored[0].collision_free
