"""Paper 002, Sec. 4.3: locally-optimal IOC against the graph-based learner, on one task.

Three versions of :func:`hioc.trajopt.local_ioc.locally_optimal_ioc` (the paper's three):

* ``line``: LTO from the straight line, random initial weights (the graph learner's own draw);
* ``random``: LTO from the straight line and random smooth starts, features averaged, random
  initial weights;
* ``refine``: LTO from the straight line, starting from the graph-learned weights.

Each runs on (up to ``local_ioc_scenes`` of) the training scenes; its loss and feature-matching
gap curves go to the report and the figure ``local_ioc.png``, and its final weights drive LTO +
random on the test scenes, scored by the task metrics beside the graph-learned weights.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from hioc.experiments.manipulation_table1 import (
    TASK_PARAMETERS,
    Table1Settings,
    lto_from,
    random_starts,
)
from hioc.parallel import map_in_order
from hioc.trajopt.local_ioc import locally_optimal_ioc
from hioc.verdicts import describe_curve, levels_off
from hioc.worlds.arm.tasks import TaskScene, evaluate_trajectory, summarize

__all__ = ["VERSIONS", "local_ioc_task"]

FIELDS = ("in_collision_pct", "wrong_side_pct", "normal_deviation_deg", "above_electronics_pct")

#: The three versions: (name in the report, LTO starts, initial weights).
VERSIONS = (
    ("LTO from the straight line", "line", "random"),
    ("LTO from random starts", "random", "random"),
    ("refine the graph-learned cost", "line", "graph"),
)


def _lto_scored(ts: TaskScene, weights: np.ndarray, starts: Any, settings: Table1Settings) -> Any:
    """The task metrics of LTO's executed trajectory from ``starts`` in one scene."""
    return evaluate_trajectory(ts, lto_from(ts, weights, starts, settings))


def local_ioc_task(
    scenes: list[TaskScene],
    demos: list[np.ndarray],
    train: list[int],
    test: list[int],
    graph_weights: np.ndarray,
    settings: Table1Settings,
    *,
    n_scenes: int,
    max_iter: int,
    n_random: int,
    seed: int,
    progress: bool = False,
    executor: Any = None,
) -> dict[str, Any]:
    """Run the three versions on one task; a JSON-able dict for the report.

    With an ``executor``, every LTO run of the fits and of the test scores is a task there, one a
    scene (the same results: nothing random is drawn on a worker)."""
    d = graph_weights.size
    random_init = np.random.default_rng(seed).uniform(0.5, 1.5, d)  # MultiSceneMaxEntIOC's draw
    use = train[:n_scenes]
    task = scenes[use[0]].task.name
    out: dict[str, Any] = {"task": task, "n_train_scenes": len(use), "versions": []}
    eval_rng = np.random.default_rng([seed, 4300])
    starts = {i: random_starts(scenes[i], settings, eval_rng) for i in test}

    def scores(weights: np.ndarray) -> tuple[dict[str, float], dict[str, list[float]]]:
        calls = [(scenes[i], weights, starts[i], settings) for i in test]
        ms = map_in_order(_lto_scored, calls, executor)
        return summarize(ms), {f: [float(getattr(m, f)) for m in ms] for f in FIELDS}

    summary, per_scene = scores(graph_weights)
    out["graph"] = {"test_summary": summary, "test_per_scene": per_scene}
    for name, kind, init in VERSIONS:
        t0 = time.perf_counter()
        res = locally_optimal_ioc(
            [scenes[i] for i in use], [demos[i] for i in use],
            init=random_init if init == "random" else graph_weights, starts=kind,
            n_random=n_random, parameters=TASK_PARAMETERS[task],
            lto_iterations=settings.lto_iterations, n_waypoints=settings.n_waypoints,
            duration=settings.lto_duration, max_iter=max_iter, seed=seed, progress=progress,
            executor=executor,
        )  # fmt: skip
        seconds = time.perf_counter() - t0
        summary, per_scene = scores(res.weights)
        flat = levels_off(res.history["gap"])
        out["versions"].append({
            "name": name, "starts": kind, "init": init, "converged": res.converged,
            "n_iter": res.n_iter, "history": res.history, "weights": res.weights.tolist(),
            "seconds": seconds, "test_summary": summary, "test_per_scene": per_scene,
            "gap_curve": describe_curve(res.history["gap"]),
            "gap_levels_off": flat.to_dict(),
        })  # fmt: skip
    return out
