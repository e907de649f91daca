"""One LTO and one CHOMP iteration, 7-DOF, 100 waypoints, against one feature evaluation.

Issue 15's bar: one covariant iteration of LTO (paper 002, Eq. 5), including the forward-difference
gradient of the learned histogram cost over all joints of all waypoints (``dof + 1`` batched
evaluations of the feature quantities), within 20x the cost of one feature evaluation of the
trajectory's points (:meth:`hioc.worlds.arm.tasks.TaskScene.features`, the baseline), both timed
in the same run (best of ``repeats``). A CHOMP iteration (analytic sphere Jacobians and box
distances) is reported beside it. The trajectory is a smooth random perturbation of the straight
line in a random laptop scene; the weights are random (the timing does not depend on them).

    hioc bench trajopt             # WAM, 100 waypoints
    hioc bench trajopt --quick     # WAM, 20 waypoints
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hioc._validation import check_param
from hioc.bench.common import BenchResult, timed
from hioc.errors import InvalidParameterError
from hioc.trajopt import (
    CHOMP_DURATION,
    LTO_PARAMETERS,
    AccelerationMetric,
    LearnedCost,
    SphereObstacleCost,
    smooth_perturbations,
)
from hioc.worlds.arm.features import DEFAULT_GROUPS
from hioc.worlds.arm.robots import ARMS
from hioc.worlds.arm.tasks import make_task_scene

__all__ = ["Config", "run"]

TARGET_RATIO = 20.0
"""Issue 15: an LTO iteration within 20 feature evaluations of the trajectory's points."""


@dataclass(frozen=True)
class Config:
    """Sizes of the trajectory-optimisation benchmark.

    Attributes
    ----------
    n_waypoints : int
        Free waypoints of the trajectory (issue 15: 100).
    arm : str
        ``wam`` or ``panda`` (7 joints).
    repeats : int
        Timed repeats (the best is kept).
    seed : int
    """

    n_waypoints: int = 100
    arm: str = "wam"
    repeats: int = 5
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """20 waypoints, 3 repeats (well under a second once the kernel is compiled)."""
        return cls(n_waypoints=20, repeats=3)

    def __post_init__(self) -> None:
        owner = "trajopt.Config"
        check_param(owner, "n_waypoints", self.n_waypoints, int, 1, None, closed="left")
        check_param(owner, "repeats", self.repeats, int, 1, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")
        if self.arm not in ARMS:
            raise InvalidParameterError(
                f"The 'arm' parameter of {owner} must be one of {sorted(ARMS)}. Got {self.arm!r}."
            )


def _iteration(metric, cost, xi, start, goal, eta, step, lower, upper):
    """One covariant update: smoothness and cost gradients, A^-1 solve, clip."""
    _, g_smooth = metric.smoothness(xi, start, goal)
    _, g_cost = cost(xi)
    return np.clip(xi - step * metric.solve(eta * g_smooth + g_cost), lower, upper)


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Time one feature evaluation, one LTO iteration and one CHOMP iteration; one row each."""
    result = BenchResult(
        "trajopt",
        f"One LTO iteration (forward-difference gradient of the learned cost) and one CHOMP "
        f"iteration on a {config.n_waypoints}-waypoint {config.arm} trajectory, against one feature "
        "evaluation of its waypoints.",
        config,
        progress=progress,
    )
    rng = np.random.default_rng(config.seed)
    ts = make_task_scene("laptop", config.arm, rng=rng, n_obstacles=4)
    arm = ts.arm
    n = config.n_waypoints
    xi = smooth_perturbations(
        ts.start, ts.goal, n, 1, scale=0.2, rng=rng, lower=arm.lower, upper=arm.upper
    )
    d_feat = sum(g.n_bins for g in DEFAULT_GROUPS)
    learned = LearnedCost(ts.scene, rng.uniform(0, 1, d_feat), ts.start, upright=ts.upright)
    obstacles = SphereObstacleCost.from_scene(ts.scene)
    ts.features(xi[0])  # compile (or load) the distance kernel
    base = timed(lambda: ts.features(xi[0]), repeats=config.repeats)
    eta, step = LTO_PARAMETERS["constrained"]
    metric = AccelerationMetric(n)
    lto_it = timed(
        lambda: _iteration(metric, learned, xi, ts.start, ts.goal, eta, step, arm.lower, arm.upper),
        repeats=config.repeats,
        trace_memory=True,
    )
    chomp_metric = AccelerationMetric(n, CHOMP_DURATION)
    chomp_it = timed(
        lambda: _iteration(
            chomp_metric, obstacles, xi, ts.start, ts.goal, 1.0, 0.005, arm.lower, arm.upper
        ),
        repeats=config.repeats,
        trace_memory=True,
    )
    common = {
        "n_waypoints": n,
        "n_joints": arm.n_joints,
        "n_spheres": arm.n_spheres,
        "n_boxes": len(ts.scene.boxes),
        "baseline": "one feature evaluation of the trajectory's waypoints",
        "baseline_seconds": base.seconds,
    }
    result.add(
        "lto-iteration",
        seconds=lto_it.seconds,
        ratio_to_features=lto_it.seconds / base.seconds,
        target_ratio=TARGET_RATIO,
        within_target=bool(lto_it.seconds / base.seconds <= TARGET_RATIO),
        feature_evaluations=arm.n_joints + 1,
        peak_traced_mb=lto_it.peak_mb,
        **common,
    )
    result.add(
        "chomp-iteration",
        seconds=chomp_it.seconds,
        ratio_to_features=chomp_it.seconds / base.seconds,
        peak_traced_mb=chomp_it.peak_mb,
        **common,
    )
    return result
