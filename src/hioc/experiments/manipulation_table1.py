"""Paper 002's Table 1 on a test scene: CHOMP, the least-cost graph path, and LTO from three starts.

For one test scene, the learned weights and its :class:`~hioc.worlds.arm.learning.PlannedPaths`
(least-cost path and 25 MaxEnt samples, interpolated 10x), the executed trajectory of every
method of Table 1 (Sec. 4.1-4.2):

* **CHOMP + obstacle avoidance** (:func:`hioc.trajopt.chomp`: step 0.005, 0.1 m threshold, unit
  weights, 200 iterations), from the straight line and ``n_random - 1`` random smooth Gaussian
  perturbations of it; executed: the lowest final CHOMP objective;
* **Least-cost graph path**: the cheapest graph path under the learned cost, interpolated 10x;
* **LTO + random**: LTO (:func:`hioc.trajopt.lto`) from *the same* starts CHOMP had;
* **LTO + least-cost**: LTO from the least-cost graph path;
* **LTO + sampled**: LTO from the 25 sampled graph paths (no rejection: the paper samples);

LTO executes the lowest-cost refined trajectory (``eta U_smooth + sum theta^T f``). Every start is
resampled by arc length to ``n_waypoints`` free waypoints between the fixed start and goal. The
parameter set follows the task (:data:`TASK_PARAMETERS`): the carry tasks, whose motions are
constrained (tool upright), get paper 002's constrained set (eta = 10, 1/lambda = 0.01), the
approach tasks the set for larger motions (eta = 4, 1/lambda = 0.025).

:func:`scene_record` stores a scene's boxes and the methods' hand paths for the 3-D pictures.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from hioc.errors import InvalidParameterError
from hioc.trajopt import (
    CHOMP_DURATION,
    DEFAULT_DURATION,
    LearnedCost,
    chomp,
    lto,
    smooth_perturbations,
    straight_line,
)
from hioc.worlds.arm.kinematics import link_frames
from hioc.worlds.arm.learning import PlannedPaths
from hioc.worlds.arm.tasks import TaskScene, evaluate_trajectory, interpolate, summarize

__all__ = [
    "HUMAN",
    "METHODS",
    "TASK_PARAMETERS",
    "Table1Collector",
    "Table1Settings",
    "free_waypoints",
    "scene_record",
    "table1_paths",
]

HUMAN = "Human"
#: The rows of paper 002's Table 1, in its order.
METHODS = (
    HUMAN,
    "CHOMP + obstacle avoidance",
    "Least-cost graph path",
    "LTO + random",
    "LTO + least-cost",
    "LTO + sampled",
)
#: LTO's parameter set per task (module docstring).
TASK_PARAMETERS = {
    "approach_right": "aggressive",
    "approach_left": "aggressive",
    "move_can": "constrained",
    "laptop": "constrained",
}


@dataclass(frozen=True)
class Table1Settings:
    """How the trajectory optimisers run on the test scenes.

    Attributes
    ----------
    n_waypoints : int
        Free waypoints of every optimised trajectory (start and goal are extra).
    n_random : int
        Starts of CHOMP and LTO + random: the straight line and ``n_random - 1`` perturbations.
    random_scale : float
        Largest marginal standard deviation of the perturbations (radians).
    lto_iterations, chomp_iterations : int
        Paper 002: 100 and 200.
    lto_duration, chomp_duration : float
        Time scales of the metric (docs/trajopt.md, "Time scale").
    """

    n_waypoints: int = 38
    n_random: int = 5
    random_scale: float = 0.3
    lto_iterations: int = 100
    chomp_iterations: int = 200
    lto_duration: float = DEFAULT_DURATION
    chomp_duration: float = CHOMP_DURATION


def free_waypoints(q: Any, n_waypoints: int) -> np.ndarray:
    """The free waypoints (n_waypoints, dof) of a joint path (T, dof) resampled by arc length."""
    return interpolate(np.asarray(q, dtype=float), n_waypoints + 2)[1:-1]


def random_starts(ts: TaskScene, settings: Table1Settings, rng: np.random.Generator) -> np.ndarray:
    """The straight line and ``n_random - 1`` smooth perturbations, (n_random, n_waypoints, dof)."""
    n = settings.n_waypoints
    line = straight_line(ts.start, ts.goal, n)
    if settings.n_random == 1:
        return line
    pert = smooth_perturbations(
        ts.start, ts.goal, n, settings.n_random - 1, scale=settings.random_scale, rng=rng,
        lower=ts.arm.lower, upper=ts.arm.upper,
    )  # fmt: skip
    return np.concatenate([line, pert])


def lto_from(ts: TaskScene, weights: Any, xi0: np.ndarray, settings: Table1Settings) -> np.ndarray:
    """LTO's executed trajectory (n_waypoints + 2, dof) from starts xi0 (B, n_waypoints, dof)."""
    cost = LearnedCost(ts.scene, weights, ts.start, upright=ts.upright)
    out = lto(cost, xi0, ts.goal, parameters=TASK_PARAMETERS[ts.task.name],
              n_iterations=settings.lto_iterations, duration=settings.lto_duration)  # fmt: skip
    return out.trajectory


def table1_paths(
    ts: TaskScene,
    weights: Any,
    plan: PlannedPaths,
    demonstration: np.ndarray,
    settings: Table1Settings,
    rng: np.random.Generator,
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """The executed joint trajectory (T, dof) of every method of :data:`METHODS` on one scene.

    Returns the trajectories and the seconds each optimiser took (CHOMP and the three LTOs).
    """
    seconds: dict[str, float] = {}
    starts = random_starts(ts, settings, rng)
    t0 = time.perf_counter()
    res = chomp(ts.scene, starts, ts.start, ts.goal, n_iterations=settings.chomp_iterations,
                duration=settings.chomp_duration, include_target=True)  # fmt: skip
    seconds["CHOMP + obstacle avoidance"] = time.perf_counter() - t0
    n = settings.n_waypoints
    least = free_waypoints(plan.least_cost_trajectory, n)[None]
    samples = plan.sample_trajectories or [plan.least_cost_trajectory]
    sampled = np.stack([free_waypoints(q, n) for q in samples])
    paths = {
        HUMAN: np.asarray(demonstration, dtype=float),
        "CHOMP + obstacle avoidance": res.full()[int(np.argmin(res.objective[-1]))],
        "Least-cost graph path": plan.least_cost_trajectory,
    }
    for name, xi0 in (("LTO + random", starts), ("LTO + least-cost", least),
                      ("LTO + sampled", sampled)):  # fmt: skip
        t0 = time.perf_counter()
        paths[name] = lto_from(ts, weights, xi0, settings)
        seconds[name] = time.perf_counter() - t0
    return paths, seconds


#: The per-trajectory metrics of Table 1 (fields of TrajectoryMetrics).
METRIC_FIELDS = ("in_collision_pct", "wrong_side_pct", "normal_deviation_deg",
                 "above_electronics_pct", "success")  # fmt: skip


class Table1Collector:
    """Runs :func:`table1_paths` on the test scenes of one task and keeps what the report needs.

    ``add`` once per test scene; ``result()`` gives a JSON-able dict: ``summary`` (per method,
    :func:`~hioc.worlds.arm.summarize`), ``per_scene`` (per method and metric, one value per test
    scene in order: the paired scores of the verdicts), ``seconds`` (per optimiser, summed over
    the scenes) and ``example`` (:func:`scene_record` of the first test scene).
    """

    def __init__(self, task: str, settings: Table1Settings, rng: np.random.Generator) -> None:
        self.task, self.settings, self.rng = task, settings, rng
        self.metrics: dict[str, list] = {m: [] for m in METHODS}
        self.seconds: dict[str, float] = {}
        self.example: dict[str, Any] | None = None

    def add(self, ts: TaskScene, weights: Any, plan: PlannedPaths, demonstration: Any) -> None:
        """Run every method on one test scene."""
        paths, seconds = table1_paths(ts, weights, plan, demonstration, self.settings, self.rng)
        for name, q in paths.items():
            self.metrics[name].append(evaluate_trajectory(ts, q))
        for name, s in seconds.items():
            self.seconds[name] = self.seconds.get(name, 0.0) + s
        if self.example is None:
            self.example = scene_record(ts, paths)

    def extend(self, other: Table1Collector) -> None:
        """Append the scenes ``other`` collected (same task and settings) after this one's."""
        if other.task != self.task or other.settings != self.settings:
            raise InvalidParameterError(
                f"Table1Collector.extend needs the same task and settings; got {other.task!r} "
                f"after {self.task!r}."
            )
        for name, ms in other.metrics.items():
            self.metrics[name].extend(ms)
        for name, sec in other.seconds.items():
            self.seconds[name] = self.seconds.get(name, 0.0) + sec
        if self.example is None:
            self.example = other.example

    def result(self) -> dict[str, Any]:
        """The JSON-able summary (class docstring)."""
        per_scene = {
            name: {f: [float(getattr(m, f)) for m in ms] for f in METRIC_FIELDS}
            for name, ms in self.metrics.items()
        }
        return {
            "task": self.task,
            "parameters": TASK_PARAMETERS[self.task],
            "summary": {name: summarize(ms) for name, ms in self.metrics.items()},
            "per_scene": per_scene,
            "seconds": self.seconds,
            "example": self.example,
        }


def scene_record(ts: TaskScene, paths: dict[str, np.ndarray]) -> dict[str, Any]:
    """JSON-able boxes of a scene and the hand paths (T, 3) of ``paths``, for the 3-D pictures."""
    scene = ts.scene
    boxes = [{"name": "table", "corners": scene.table.corners().tolist(), "kind": "table"}] + [
        {
            "name": b.name,
            "corners": b.corners().tolist(),
            "kind": "electronic" if b.electronic else ("target" if i == scene.target else "object"),
        }
        for i, b in enumerate(scene.objects)
    ]
    hands = {
        name: link_frames(ts.arm, np.asarray(q, dtype=float))[0][:, -1, :3, 3].tolist()
        for name, q in paths.items()
    }
    return {"task": ts.task.name, "boxes": boxes, "hand_paths": hands}
