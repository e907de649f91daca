"""Does the projected data carry the task's preference? A check for the held-out comparison.

A learned cost can only beat the constant-feature model where the projected demonstrations
(Eq. 3) differ from what the constant model already predicts: MaxEnt paths on the scene's graph
whose probability depends on their node count alone. This module measures that difference in
the task's own terms, node by node:

* move_can: the tool axis' deviation from upright (degrees) at a node;
* approach_right / approach_left: 100 where the hand is on the wrong side of the target, else 0;
* laptop: 100 where the hand is above the laptop, else 0.

For a scene with graph G and node measure ``m(v)``, the projected demonstration's value is the
mean of ``m`` over the nodes its path enters (start excluded, goal included: the nodes whose
features a path pays for); a model's value is the same mean in expectation under its MaxEnt path
distribution from the start to the goal,

    E[sum_{v entered} m(v)] / E[number of nodes entered] = sum_v D(v) m(v) / sum_v D(v),

with ``D(v)`` the expected visits of ``v`` (the forward pass of :func:`expected_edge_visits`,
summed over the in-edges of ``v``). If the projections' value equals the constant model's, the
projected data carry no preference for this measure beyond path length, whatever the users did;
the users' own value (the same measure over their trajectory points) says what there was to keep.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc.estimators.manipulation import SceneGraph
from hioc.planning import expected_edge_visits, soft_cost_to_go
from hioc.verdicts import mean_se
from hioc.worlds.arm import TaskScene
from hioc.worlds.arm.features import arm_quantities

__all__ = ["MEASURE_NAME", "expected_mean", "node_measure", "preference_check"]

MEASURE_NAME = {"approach_right": "wrong side (% of nodes)", "approach_left": "wrong side (% of nodes)",
                "move_can": "tilt from upright (deg)", "laptop": "above laptop (% of nodes)"}  # fmt: skip


def node_measure(task: str, task_scene: TaskScene, q: np.ndarray) -> np.ndarray:
    """The task's measure (see the module docstring) at every configuration of ``q`` (B, n): (B,).

    The same quantities as :func:`hioc.worlds.arm.evaluate_trajectory` uses for the task's
    Table 1 column, at single configurations.
    """
    quantities = arm_quantities(task_scene.scene, np.asarray(q, dtype=np.float64),
                                start=task_scene.start, upright=task_scene.upright)  # fmt: skip
    if task == "move_can":
        return quantities["normal_deviation"]
    if task == "laptop":
        return 100.0 * (quantities["above_electronic"] > 0.5)
    dy = quantities["target_dy"]
    return 100.0 * ((dy > 0) if task == "approach_right" else (dy < 0))


def expected_mean(scene: SceneGraph, weights: np.ndarray, values: np.ndarray) -> float:
    """Mean of ``values`` (N,) over the nodes a MaxEnt path of ``weights`` enters, in expectation.

    ``sum_v D(v) values(v) / sum_v D(v)`` with ``D`` the expected node visits from the scene's
    start to its goal (the goal counted once, the start not unless re-entered).
    """
    graph, columns = scene.load()
    costs = np.asarray(weights, dtype=np.float64)[columns].sum(axis=1)[graph.heads]
    soft = soft_cost_to_go(graph, costs, scene.goal_node, tol=1e-10)
    visits = expected_edge_visits(graph, costs, scene.start_node, scene.goal_node, values=soft)
    node_visits = np.bincount(graph.heads, weights=visits, minlength=scene.n_nodes)
    return float(node_visits @ values / node_visits.sum())


def preference_check(
    task: str,
    scenes: list[TaskScene],
    demos: list[Any],
    graphs: list[SceneGraph],
    index: list[int],
    models: dict[str, np.ndarray],
) -> dict[str, Any]:
    """The measure of the users, of their projections and of every model, on scenes ``index``.

    ``models`` maps a name to its weights (D,). Returns, as JSON pairs (mean, s.e. over the
    scenes): ``"users"`` (over the trajectory points), ``"projection"`` (over the projected
    path's entered nodes), one entry per model (in expectation), and for every model the paired
    ``"projection - NAME"`` with ``"scenes below NAME"`` (how many projections score lower,
    i.e. prefer the measure's good side more than the model does).
    """
    users, proj = [], []
    per_model: dict[str, list[float]] = {name: [] for name in models}
    for i in index:
        ts, g = scenes[i], graphs[i]
        users.append(float(node_measure(task, ts, demos[i].q).mean()))
        values = node_measure(task, ts, np.asarray(g.positions()))
        proj.append(float(values[np.asarray(g.paths[0])[1:]].mean()))
        for name, w in models.items():
            per_model[name].append(expected_mean(g, w, values))
    out: dict[str, Any] = {"measure": MEASURE_NAME[task], "n": len(index),
                           "users": list(mean_se(users)), "projection": list(mean_se(proj))}  # fmt: skip
    p = np.asarray(proj)
    for name, vals in per_model.items():
        v = np.asarray(vals)
        out[name] = list(mean_se(v))
        out[f"projection - {name}"] = list(mean_se(p - v))
        out[f"scenes below {name}"] = int(np.sum(p < v))
    return out
