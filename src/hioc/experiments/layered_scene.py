"""One scene of paper 001's evaluation: every method's trajectory, scored by the task criteria.

:func:`evaluate_scene` plans graph paths from the learned cost, puts the waypoint LQR around them,
and scores the straight line, the least-cost path, the graph paths with rejection (without LQR),
the LQR mean and the LQR samples with rejection (with LQR), each checked densely
(:func:`hioc.worlds.arm.layered.densify`). Used by :mod:`hioc.experiments.layered`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc.estimators.manipulation import SceneGraph
from hioc.lqr import WaypointLQR
from hioc.worlds.arm import TaskScene, evaluate_trajectory
from hioc.worlds.arm.layered import (
    densify,
    first_success,
    lqr_trajectories,
    path_waypoints,
    waypoint_problem,
)
from hioc.worlds.arm.learning import plan_paths

__all__ = ["METHODS", "WITHOUT_LQR", "WITH_LQR", "evaluate_scene"]

METHODS = (
    "straight line",
    "least-cost graph path",
    "graph paths + rejection (without LQR)",
    "LQR mean of the least-cost path",
    "LQR samples + rejection (with LQR)",
)
"""The trajectories scored on every scene; the last is paper 001's method, the third its ablation."""

WITH_LQR, WITHOUT_LQR = METHODS[4], METHODS[2]


def _graph_candidates(plan: Any) -> tuple[list[np.ndarray], list[np.ndarray], list[Any]]:
    """Node paths, interpolated trajectories and a-priori metrics: least-cost first, then samples."""
    paths = [plan.least_cost, *plan.samples]
    trajs = [plan.least_cost_trajectory, *plan.sample_trajectories]
    return paths, trajs, [plan.least_cost_metrics, *plan.metrics]


def evaluate_scene(
    task_scene: TaskScene,
    graph: SceneGraph,
    weights: np.ndarray,
    lqr: WaypointLQR,
    config: Any,
    rng: np.random.Generator,
    reference_q: np.ndarray | None = None,
    *,
    keep: bool = False,
) -> dict[str, Any]:
    """Every method's trajectory on one scene, scored by paper 001's criteria.

    ``config`` is a :class:`hioc.experiments.layered.Config`. ``reference_q`` (the withheld
    demonstration) sets the thresholds of "completes the task" and
    is scored as ``"human"``; it is never used to choose a trajectory. With ``keep`` the graph
    paths, the LQR samples around the least-cost path and the chosen trajectories are returned
    too (for the figures).
    """
    step = config.collision_step

    def score(q: np.ndarray, reference: Any = None) -> Any:
        return evaluate_trajectory(task_scene, densify(q, step), reference=reference)

    reference = None if reference_q is None else score(reference_q)
    plan = plan_paths(weights, graph, task_scene, n_samples=config.n_paths, rng=rng)
    paths, graph_trajs, graph_metrics = _graph_candidates(plan)
    if step > 0:  # the rejection checks the graph paths as densely as everything else
        graph_metrics = [score(q) for q in graph_trajs]
    positions = graph.positions()
    problems = [
        waypoint_problem(task_scene, path_waypoints(positions, p), horizon=config.horizon,
                         dt=config.dt)
        for p in paths
    ]  # fmt: skip
    # Without LQR: the first interpolated graph path that meets the task criteria.
    pick = next((i for i, m in enumerate(graph_metrics) if m.success), 0)
    chosen: dict[str, np.ndarray] = {
        "straight line": task_scene.straight_line(config.horizon + 1),
        "least-cost graph path": graph_trajs[0],
        WITHOUT_LQR: graph_trajs[pick],
        "LQR mean of the least-cost path": np.clip(
            lqr.distribution(problems[0]).mean, task_scene.arm.lower, task_scene.arm.upper
        ),
    }
    # With LQR: samples around each path in turn, the first that meets the task criteria. Around
    # the least-cost path every sample is scored (the acceptance rate); elsewhere up to the first.
    first = lqr_trajectories(lqr, problems[0], config.n_lqr_samples, rng, task_scene)
    found, scored = first_success(task_scene, first, stop=False, max_step=step)
    accepted_first = float(np.mean([m.success for m in scored]))
    tried, pick_lqr = len(scored), None if found is None else first[found]
    for problem in problems[1:]:
        if pick_lqr is not None:
            break
        samples = lqr_trajectories(lqr, problem, config.n_lqr_samples, rng, task_scene)
        found, scored = first_success(task_scene, samples, max_step=step)
        tried += len(scored)
        pick_lqr = None if found is None else samples[found]
    chosen[WITH_LQR] = chosen["LQR mean of the least-cost path"] if pick_lqr is None else pick_lqr
    # How closely the LQR mean follows the least-cost path: joint-space distance (rad) to each
    # waypoint at its time, against the straight line's distance to the same waypoints.
    p0 = problems[0]
    if p0.times.size:
        gap_lqr = np.linalg.norm(chosen["LQR mean of the least-cost path"][p0.times] - p0.waypoints,
                                 axis=1).mean()  # fmt: skip
        gap_line = np.linalg.norm(chosen["straight line"][p0.times] - p0.waypoints, axis=1).mean()
    else:
        gap_lqr = gap_line = float("nan")
    out: dict[str, Any] = {
        "waypoint_gap": {"lqr_mean": float(gap_lqr), "straight_line": float(gap_line)},
        "metrics": {name: score(q, reference) for name, q in chosen.items()},
        "graph_accepted": float(np.mean([m.success for m in graph_metrics])),
        "lqr_accepted_least_cost": accepted_first,
        "lqr_tried": tried,
        "path_nodes": float(np.mean([len(p) for p in paths])),
    }
    if reference is not None:
        out["metrics"]["human"] = reference
    if keep:
        out["example"] = {
            "graph_path": np.asarray(positions[paths[0]]),
            "times": problems[0].times,
            "samples": first,
            "mean": chosen["LQR mean of the least-cost path"],
            "chosen": chosen,
            "reference": reference_q,
        }
    return out
