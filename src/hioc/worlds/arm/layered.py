"""Paper 001's second layer in an arm scene: waypoint inverse LQR around a graph path.

The layered hybrid IOC of paper 001 turns a path through a scene's roadmap (the graph layer,
:mod:`hioc.worlds.arm.learning`) into smooth joint trajectories with the waypoint MaxEnt inverse
LQR of :mod:`hioc.lqr`:

1. :func:`path_waypoints`: the configurations of the path's interior nodes are the waypoints (the
   first and last nodes are the scene's start and goal, which the LQR problem holds already);
2. :func:`waypoint_problem`: start, goal, waypoints and their times
   (:func:`hioc.lqr.assign_waypoint_times`) over a horizon of ``T`` steps;
3. :func:`lqr_demonstration`: a demonstration resampled in time to ``T + 1`` points with the
   waypoints of a graph path of its scene: the training data of :class:`hioc.lqr.WaypointLQR`;
4. :func:`lqr_trajectories`: samples of the fitted trajectory distribution conditioned on the
   path, clipped to the joint limits (an executable trajectory respects them);
5. :func:`first_success`: rejection by the task criteria (paper 001: "we take many samples ...
   and discard trajectories that violate any previously ignored aspects of the task").
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.errors import InvalidDemonstrationError, InvalidParameterError
from hioc.lqr import WaypointDemonstration, WaypointProblem, assign_waypoint_times
from hioc.worlds.arm.tasks import TaskScene, TrajectoryMetrics, evaluate_trajectory

__all__ = [
    "densify",
    "first_success",
    "lqr_demonstration",
    "lqr_trajectories",
    "path_waypoints",
    "resample_in_time",
    "waypoint_problem",
]


def path_waypoints(positions: Any, nodes: Any) -> np.ndarray:
    """Configurations of the interior nodes of a graph path, shape (len(nodes) - 2, n).

    Parameters
    ----------
    positions : array of float, shape (N, n)
        Node configurations of the roadmap (``SceneGraph.positions()``).
    nodes : array of int, shape (L,), L >= 2
        The path from the start node to the goal node.

    Raises
    ------
    InvalidParameterError
        A path of fewer than two nodes, or a node outside ``0 .. N - 1``.
    """
    pos = np.asarray(positions)
    idx = np.asarray(nodes)
    if idx.ndim != 1 or idx.size < 2 or not np.issubdtype(idx.dtype, np.integer):
        raise InvalidParameterError(
            f"a graph path must be a 1-D array of at least two node indices (start ... goal); got "
            f"shape {idx.shape} of dtype {idx.dtype}."
        )
    if idx.min() < 0 or idx.max() >= pos.shape[0]:
        raise InvalidParameterError(
            f"the graph path visits node {int(idx.max() if idx.max() >= pos.shape[0] else idx.min())}"
            f", outside the roadmap's {pos.shape[0]} nodes; pass the path with its own scene."
        )
    return np.array(pos[idx[1:-1]], dtype=np.float64)


def resample_in_time(q: Any, n_points: int) -> np.ndarray:
    """A trajectory (T, n) evenly timed over its points, resampled to ``n_points`` (linear in time).

    Unlike :func:`hioc.worlds.arm.interpolate` (even in arc length) this keeps the demonstrated
    speed profile: point ``i`` of the result is at time ``i / (n_points - 1)`` of the motion.
    """
    check_param("resample_in_time", "n_points", n_points, int, 2, None, closed="left")
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] < 2:
        raise InvalidDemonstrationError(
            f"resample_in_time needs a trajectory of shape (T, n) with T >= 2; got {arr.shape}."
        )
    if arr.shape[0] == n_points:
        return arr.copy()
    s_old = np.linspace(0.0, 1.0, arr.shape[0])
    s_new = np.linspace(0.0, 1.0, n_points)
    return np.stack([np.interp(s_new, s_old, arr[:, j]) for j in range(arr.shape[1])], axis=1)


def waypoint_problem(
    task_scene: TaskScene, waypoints: Any, *, horizon: int, dt: float
) -> WaypointProblem:
    """The LQR problem of a scene's start and goal and the waypoints of one graph path.

    The waypoint times come from :func:`hioc.lqr.assign_waypoint_times` (see its rule), at test
    time and for the training data alike, so that the learned waypoint penalty is the one the
    problems at test time are posed with. A path with more interior nodes than the horizon has
    free steps (``horizon - 1``) keeps that many of them, evenly spaced along the path.
    """
    if not isinstance(task_scene, TaskScene):
        raise InvalidParameterError(
            f"waypoint_problem needs a TaskScene; got {type(task_scene).__name__}."
        )
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, task_scene.arm.n_joints)
    if w.shape[0] > horizon - 1:
        w = w[np.unique(np.linspace(0, w.shape[0] - 1, horizon - 1).round().astype(int))]
    times = assign_waypoint_times(w, task_scene.start, task_scene.goal, horizon)
    return WaypointProblem(task_scene.start, task_scene.goal, w, times, horizon, dt)


def lqr_demonstration(
    task_scene: TaskScene, q: Any, waypoints: Any, *, horizon: int, dt: float
) -> WaypointDemonstration:
    """A demonstrated trajectory ``q`` (T, n) of ``task_scene`` as LQR training data.

    ``q`` is resampled in time to ``horizon + 1`` points (:func:`resample_in_time`) and paired with
    the problem of :func:`waypoint_problem` for ``waypoints`` (those of a graph path of the same
    scene: the projection of ``q`` onto the scene's roadmap, or the least-cost path of the learned
    graph cost).
    """
    problem = waypoint_problem(task_scene, waypoints, horizon=horizon, dt=dt)
    traj = resample_in_time(q, horizon + 1)
    if not np.allclose(traj[0], task_scene.start, atol=1e-6):
        raise InvalidDemonstrationError(
            "the demonstration does not start at its scene's start configuration (max joint "
            f"difference {np.abs(traj[0] - task_scene.start).max():.4f} rad)."
        )
    return WaypointDemonstration(problem, traj)


def lqr_trajectories(
    model: Any, problem: WaypointProblem, n: int, rng: np.random.Generator, task_scene: TaskScene
) -> np.ndarray:
    """``n`` trajectories (n, T + 1, joints) sampled from ``model`` given ``problem``, in the limits.

    ``model`` is a fitted :class:`hioc.lqr.WaypointLQR`. Samples are clipped to the arm's joint
    limits and their first point set to the start exactly (the distribution starts there already).
    """
    check_param("lqr_trajectories", "n", n, int, 1, None, closed="left")
    arm = task_scene.arm
    samples = np.asarray(model.sample(problem, n, rng), dtype=np.float64)
    samples = np.clip(samples, arm.lower, arm.upper)
    samples[:, 0] = task_scene.start
    return samples


def densify(q: Any, max_step: float) -> np.ndarray:
    """A trajectory (T, n) with points inserted evenly in time, so that no joint moves more than
    ``max_step`` radians between two consecutive points (the same number of sub-steps in every
    segment, so a fraction of the points is still a fraction of the time).

    The task criteria (collision, side, tilt) are checked at the points of a trajectory; between
    two of 30 points an arm link can sweep through a thin obstacle. ``max_step <= 0`` returns
    ``q`` unchanged.
    """
    arr = np.asarray(q, dtype=np.float64)
    if max_step <= 0 or arr.ndim != 2 or arr.shape[0] < 2:
        return arr
    worst = float(np.abs(np.diff(arr, axis=0)).max())
    k = max(1, math.ceil(worst / max_step))
    if k == 1:
        return arr
    t_old = np.arange(arr.shape[0], dtype=np.float64)
    t_new = np.linspace(0.0, arr.shape[0] - 1, (arr.shape[0] - 1) * k + 1)
    return np.stack([np.interp(t_new, t_old, arr[:, j]) for j in range(arr.shape[1])], axis=1)


def first_success(
    task_scene: TaskScene,
    candidates: Iterable[np.ndarray],
    *,
    stop: bool = True,
    max_step: float = 0.0,
) -> tuple[int | None, list[TrajectoryMetrics]]:
    """Rejection by the task criteria: the index of the first candidate that succeeds.

    Each candidate (T, n) is scored by :func:`~hioc.worlds.arm.evaluate_trajectory` with the
    task's fixed a-priori thresholds (the held-out demonstration is never looked at); success means
    collision-free and completing the task. With ``stop`` the candidates after the first success
    are not scored. ``max_step > 0`` scores each candidate at the points of :func:`densify`.

    Returns
    -------
    (int or None, list of TrajectoryMetrics)
        The index of the first success (None if none succeeds) and the metrics of the candidates
        scored.
    """
    scored: list[TrajectoryMetrics] = []
    found = None
    for i, q in enumerate(candidates):
        m = evaluate_trajectory(task_scene, densify(q, max_step))
        scored.append(m)
        if m.success and found is None:
            found = i
            if stop:
                break
    return found, scored
