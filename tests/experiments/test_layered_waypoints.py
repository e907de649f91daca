"""hioc.experiments.layered_waypoints: how closely the LQR mean follows its waypoints."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hioc.errors import InvalidParameterError
from hioc.experiments import layered
from hioc.experiments.layered_waypoints import (
    noisy_waypoints,
    scaled_waypoint_penalty,
    study,
    waypoint_gaps,
)
from hioc.lqr import (
    WaypointDemonstration,
    WaypointLQRParams,
    WaypointProblem,
    trajectory_distribution,
)


def _pd(rng, size, low=0.05):
    X = rng.standard_normal((size, size))
    return X @ X.T / size + low * np.eye(size)


def _case(seed, n=2, T=12):
    rng = np.random.default_rng(seed)
    params = WaypointLQRParams(_pd(rng, 4 * n + 1), _pd(rng, 3 * n), _pd(rng, 3 * n))
    start, goal = rng.standard_normal(n), rng.standard_normal(n)
    problem = WaypointProblem(start, goal, 2 * rng.standard_normal((2, n)), [4, 8], T)
    traj = trajectory_distribution(params, problem).sample(1, rng)[0]
    return params, WaypointDemonstration(problem, traj)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_stronger_waypoint_penalty_brings_the_mean_monotonically_to_the_waypoints(seed):
    """The mean of exp(-E) minimises E = f + c g (g: the waypoint cost under Theta_w), so g at the
    mean never rises with c; the waypoints are reachable at rest (times 3 apart), so g -> 0."""
    params, demo = _case(seed)
    scales = [0.01, 0.1, 1.0, 10.0, 100.0, 1e4, 1e6]
    g = [waypoint_gaps(scaled_waypoint_penalty(params, c), demo)["penalty"] / c for c in scales]
    assert all(b <= a * (1 + 1e-9) + 1e-12 for a, b in itertools.pairwise(g))
    first = waypoint_gaps(scaled_waypoint_penalty(params, 0.01), demo)["mean"]
    last = waypoint_gaps(scaled_waypoint_penalty(params, 1e6), demo)["mean"]
    assert last < 1e-3 * first


def test_without_the_waypoint_penalty_the_waypoints_do_not_move_the_mean():
    params, demo = _case(3)
    off = scaled_waypoint_penalty(params, 0.0)
    moved = WaypointProblem(demo.problem.start, demo.problem.goal, demo.problem.waypoints + 5.0,
                            demo.problem.times, demo.problem.horizon)  # fmt: skip
    a = trajectory_distribution(off, demo.problem).mean
    b = trajectory_distribution(off, moved).mean
    np.testing.assert_allclose(a, b, atol=1e-10)
    with pytest.raises(InvalidParameterError, match="c"):
        scaled_waypoint_penalty(params, -1.0)


def test_noise_free_synthetic_waypoints_are_the_demonstrations_own_points():
    params, demo = _case(4)
    same = noisy_waypoints(demo, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(same.problem.waypoints, demo.trajectory[demo.problem.times])
    np.testing.assert_array_equal(same.problem.times, demo.problem.times)
    assert waypoint_gaps(params, same)["demo"] == 0.0
    noisy = noisy_waypoints(demo, 0.3, np.random.default_rng(0))
    assert waypoint_gaps(params, noisy)["demo"] > 0.0


def test_trial_split_is_a_seeded_70_30_partition():
    config = layered.Config(n_scenes=64)
    train, test = layered.trial_split(config, "move_can", 64, 0)
    assert (len(train), len(test)) == (45, 19)
    assert sorted(train + test) == list(range(64))
    assert layered.trial_split(config, "move_can", 64, 0) == (train, test)
    assert layered.trial_split(config, "move_can", 64, 1) != (train, test)


def test_lqr_layer_from_least_cost_paths_needs_the_graph_weights():
    config = layered.Config(lqr_paths="least_cost")
    with pytest.raises(InvalidParameterError, match="weights"):
        layered.fit_lqr_layer(config, [0], [], [], [], None)


def test_study_on_a_small_folder_is_consistent(tmp_path):
    config = layered.Config(tasks="move_can", n_scenes=4, n_nodes=150, k=6, lqr_max_iter=5,
                            demo_iter=3, folder=str(tmp_path))  # fmt: skip
    s = study(config, "move_can", scales=(0.0, 1.0, 100.0), sigmas=(0.1,))
    assert (s["n_train"], s["n_test"]) == (3, 1)
    assert sum(r["scenes"] for r in s["by_waypoints"]) <= 4
    lines = {r["line"] for r in s["scaled"]}
    assert len(lines) == 1  # the straight line does not depend on Theta_w
    one = next(r for r in s["scaled"] if r["c"] == 1.0)
    assert one["mean"] == pytest.approx(s["sets"]["test"]["mean"], nan_ok=True)
    penalties = [r["penalty"] / r["c"] for r in s["scaled"] if r["c"] > 0]
    assert penalties[1] <= penalties[0] * (1 + 1e-9)
