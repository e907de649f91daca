"""Where an arm scene meets its graph: scene graphs for learning, and paths from a learned cost.

Paper 002's pipeline, per scene (Sec. 3.1):

1. :func:`scene_graph`: a roadmap from the start and the goal alone (Algorithm 1,
   :func:`hioc.roadmap.sample_roadmap`), the ~100 histogram features of its nodes
   (:func:`hioc.worlds.arm.arm_features`), the Eq. 3 projection of each demonstration
   (:func:`hioc.projection.project_demonstration`), written to disk as a
   :class:`~hioc.estimators.manipulation.SceneGraph` (what
   :class:`~hioc.estimators.manipulation.MultiSceneMaxEntIOC` learns from, Eq. 4);
2. :func:`plan_paths` on a test scene: the least-cost graph path under the learned weights, goal-
   directed samples from the learned MaxEnt path distribution, optionally kept only when they meet
   the task criteria (rejection sampling, paper 001), each interpolated (10x by default) to an
   executable joint trajectory. Issues 15 (local trajectory optimisation) and 16 (inverse LQR)
   start from these :class:`PlannedPaths`;
3. :func:`cost_along`: the learned cost of every point of a joint trajectory (inspection).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.data import Trajectory
from hioc.errors import HiocError, InvalidDemonstrationError, InvalidParameterError
from hioc.estimators.manipulation import SceneGraph
from hioc.planning import most_likely_path, sample_paths, soft_cost_to_go
from hioc.projection import project_demonstration
from hioc.roadmap import sample_roadmap, skip_roadmap
from hioc.worlds.arm.demonstrators import ArmDemonstration
from hioc.worlds.arm.features import DEFAULT_GROUPS, HistogramGroup
from hioc.worlds.arm.tasks import TaskScene, TrajectoryMetrics, evaluate_trajectory, interpolate

__all__ = [
    "PlannedPaths",
    "check_demonstration",
    "cost_along",
    "plan_paths",
    "scene_graph",
    "skip_scene_graph",
]


def check_demonstration(demo: Any, task_scene: TaskScene, index: int = 0) -> np.ndarray:
    """The joint trajectory (T, n) of ``demo`` after checking that it belongs to ``task_scene``.

    Raises
    ------
    InvalidDemonstrationError
        Not an :class:`ArmDemonstration`; demonstrated in another scene; wrong shape or NaN; a joint
        outside the arm's limits; not starting at the start or not ending at the goal.
    """
    if isinstance(demo, Trajectory):
        if not isinstance(demo.scene, TaskScene):
            raise InvalidDemonstrationError(
                f"demonstration {index} is a Trajectory without its TaskScene (scene="
                f"{type(demo.scene).__name__}); record it as Trajectory(times, q, scene=task_scene)."
            )
        demo = ArmDemonstration(demo.scene, demo.configurations, demo.name or "")
    if not isinstance(demo, ArmDemonstration):
        raise InvalidDemonstrationError(
            f"demonstration {index} is a {type(demo).__name__}, not an ArmDemonstration or a "
            "hioc.data.Trajectory; record the joint trajectory with its TaskScene: "
            "Trajectory(times, q, scene=task_scene)."
        )
    if demo.task_scene is not task_scene:
        raise InvalidDemonstrationError(
            f"demonstration {index} (user {demo.user!r}) was recorded in another scene (task "
            f"{demo.task_scene.task.name!r}, start {np.round(demo.task_scene.start, 3).tolist()}) "
            f"than the one it is given with (task {task_scene.task.name!r}, start "
            f"{np.round(task_scene.start, 3).tolist()}); pass each demonstration with its own scene."
        )
    arm = task_scene.arm
    q = np.asarray(demo.q, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 2 or q.shape[1] != arm.n_joints or not np.all(np.isfinite(q)):
        raise InvalidDemonstrationError(
            f"demonstration {index} must be a finite array (T, {arm.n_joints}) with T >= 2; got "
            f"shape {q.shape}."
        )
    out = (q < arm.lower - 1e-9) | (q > arm.upper + 1e-9)
    if out.any():
        t, j = (int(v) for v in np.argwhere(out)[0])
        raise InvalidDemonstrationError(
            f"demonstration {index} leaves the joint limits: joint {j} is {q[t, j]:.4f} rad at "
            f"point {t}, outside [{arm.lower[j]:.4f}, {arm.upper[j]:.4f}]. Clip or drop it."
        )
    for name, row, want in (("start", q[0], task_scene.start), ("goal", q[-1], task_scene.goal)):
        if not np.allclose(row, want, atol=1e-6):
            raise InvalidDemonstrationError(
                f"demonstration {index} does not {'start at the start' if name == 'start' else 'end at the goal'} "
                f"of its scene: max joint difference {np.abs(row - want).max():.4f} rad."
            )
    return q


def scene_graph(
    task_scene: TaskScene,
    demonstrations: Sequence[ArmDemonstration],
    folder: str | Path,
    *,
    n_nodes: int = 210_000,
    k: int = 15,
    n_waypoints: int = 21,
    knn_eps: float = 0.0,
    rng: np.random.Generator,
    groups: tuple[HistogramGroup, ...] = DEFAULT_GROUPS,
    gamma: float = 1.0,
    name: str = "",
    progress: bool = False,
    cache: bool = False,
) -> SceneGraph:
    """One scene's roadmap, node features and projected demonstrations, written to ``folder``.

    Parameters
    ----------
    task_scene : TaskScene
    demonstrations : sequence of ArmDemonstration or hioc.data.Trajectory
        Demonstrations recorded in ``task_scene`` (a Trajectory's ``scene`` must be it); may be
        empty for a scene only planned in.
    folder : path
        Where the scene is written (replaced if it exists).
    n_nodes, k, n_waypoints : int
        Algorithm 1's M, k and m (paper 002: 210,000, 15, 21).
    knn_eps : float
        0 for the exact k nearest neighbours, else the bound of an approximate search
        (:func:`hioc.roadmap.sample_roadmap`).
    rng : numpy.random.Generator
        Only the roadmap's nodes are drawn from it (:func:`skip_scene_graph` moves a generator on
        as this function does, without building anything).
    groups : tuple of HistogramGroup
        The feature layout (default: the 100 features of paper 002).
    gamma : float
        Weight of the transition length in the projection (Eq. 3).
    cache : bool
        Reuse ``folder`` when an earlier call wrote it from the same inputs: the same scene
        (arm, objects, start, goal, task), demonstrations, sizes, feature groups, ``gamma``,
        ``name`` and the same state of ``rng``. The scene is then opened instead of built (a
        210,000-node scene takes about 25 CPU seconds to build) and ``rng`` is set to the state the
        build left it in, so everything drawn afterwards is as without the cache.

    Returns
    -------
    SceneGraph

    Raises
    ------
    InvalidDemonstrationError
        A demonstration from another scene, outside the joint limits, or not from start to goal.
    InvalidParameterError
        Bad roadmap sizes (see :func:`hioc.roadmap.sample_roadmap`).
    """
    if not isinstance(task_scene, TaskScene):
        raise InvalidParameterError(
            f"scene_graph needs a TaskScene; got {type(task_scene).__name__}."
        )
    trajectories = [check_demonstration(d, task_scene, i) for i, d in enumerate(demonstrations)]
    arm = task_scene.arm
    key = None
    if cache:
        sizes = (n_nodes, k, n_waypoints, gamma, name) + ((knn_eps,) if knn_eps else ())
        key = _cache_key(task_scene, trajectories, rng, sizes, groups)
        found = _cached(Path(folder), key, rng)
        if found is not None:
            return found
    roadmap = sample_roadmap(
        task_scene.start, task_scene.goal, arm.lower, arm.upper, n_nodes=n_nodes, k=k,
        n_waypoints=n_waypoints, knn_eps=knn_eps, rng=rng, progress=progress,
    )  # fmt: skip
    feats = task_scene.features(roadmap.positions, groups=groups)
    paths = [project_demonstration(roadmap, q, gamma=gamma).nodes for q in trajectories]
    out = SceneGraph.write(
        folder, roadmap.graph, feats.bins, feats.offsets, roadmap.start_node, roadmap.goal_node,
        paths, name,
    )  # fmt: skip
    if key is not None:
        record = {"key": key, "rng_after": rng.bit_generator.state}
        (Path(folder) / "cache_key.json").write_text(json.dumps(record, default=int))
    return out


def skip_scene_graph(
    task_scene: TaskScene,
    *,
    n_nodes: int = 210_000,
    k: int = 15,
    n_waypoints: int = 21,
    knn_eps: float = 0.0,
    rng: np.random.Generator,
) -> None:
    """Move ``rng`` on as :func:`scene_graph` with these sizes would, building nothing.

    :func:`scene_graph` draws only its roadmap's nodes from ``rng``; this draws them and throws
    them away (milliseconds). Scene graphs built by other processes from copies of ``rng`` taken
    before each call are then those of one process building them in turn
    (:func:`hioc.experiments.manipulation_data.build_scene_graphs` with an executor).
    """
    if not isinstance(task_scene, TaskScene):
        raise InvalidParameterError(
            f"skip_scene_graph needs a TaskScene; got {type(task_scene).__name__}."
        )
    arm = task_scene.arm
    skip_roadmap(
        task_scene.start, task_scene.goal, arm.lower, arm.upper, n_nodes=n_nodes, k=k,
        n_waypoints=n_waypoints, knn_eps=knn_eps, rng=rng,
    )  # fmt: skip


def _cache_key(
    task_scene: TaskScene, trajectories: list[np.ndarray], rng: np.random.Generator,
    sizes: tuple, groups: tuple[HistogramGroup, ...],
) -> str:  # fmt: skip
    """A digest of everything :func:`scene_graph` builds a scene from."""
    h = hashlib.sha256()
    scene = task_scene.scene
    for a in (task_scene.start, task_scene.goal, *trajectories):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(b"|")
    boxes = [(b.name, b.center.tolist(), b.size.tolist(), float(b.yaw), bool(b.electronic))
             for b in (*scene.objects, scene.table)]  # fmt: skip
    text = json.dumps([task_scene.task.name, scene.arm.name, scene.target, boxes, list(sizes),
                       [(g.quantity, list(g.edges)) for g in groups],
                       rng.bit_generator.state], default=repr)  # fmt: skip
    h.update(text.encode())
    return h.hexdigest()


def _cached(folder: Path, key: str, rng: np.random.Generator) -> SceneGraph | None:
    """The scene in ``folder`` if its cache record has ``key`` (``rng`` moved on as the build did)."""
    record_file = folder / "cache_key.json"
    if not record_file.exists():
        return None
    try:
        record = json.loads(record_file.read_text())
        if record.get("key") != key:
            return None
        scene = SceneGraph.open(folder)
    except (OSError, ValueError, HiocError):
        return None  # unreadable or half-written: build it again
    rng.bit_generator.state = record["rng_after"]
    return scene


@dataclass(frozen=True, eq=False)
class PlannedPaths:
    """Paths from a learned cost in one scene, as graph node paths and as joint trajectories.

    Attributes
    ----------
    least_cost : array of int
        Nodes of the cheapest graph path (the most probable path of the MaxEnt distribution).
    least_cost_trajectory : array of float, shape (L, n)
        That path interpolated ``upsample`` times (paper 002 interpolates 10x before testing).
    samples : list of array of int
        Goal-directed paths sampled from the learned distribution ``P(path) ~ exp(-cost)``.
    sample_trajectories : list of array of float, shape (L_i, n)
    accepted : list of int
        Indices of the samples that meet the task criteria (all of them when not rejecting).
    metrics : list of TrajectoryMetrics
        Task metrics of every sample trajectory; ``least_cost_metrics`` those of the least-cost one.
    """

    least_cost: np.ndarray
    least_cost_trajectory: np.ndarray
    least_cost_metrics: TrajectoryMetrics
    samples: list[np.ndarray] = field(default_factory=list)
    sample_trajectories: list[np.ndarray] = field(default_factory=list)
    metrics: list[TrajectoryMetrics] = field(default_factory=list)
    accepted: list[int] = field(default_factory=list)

    @property
    def best(self) -> np.ndarray:
        """The first accepted sample's trajectory, else the least-cost trajectory."""
        return (
            self.sample_trajectories[self.accepted[0]]
            if self.accepted
            else self.least_cost_trajectory
        )


def _to_trajectory(positions: np.ndarray, nodes: np.ndarray, upsample: int) -> np.ndarray:
    pts = np.asarray(positions[nodes])
    return interpolate(pts, max(2, upsample * (len(nodes) - 1) + 1))


def plan_paths(
    weights: Any,
    scene: SceneGraph,
    task_scene: TaskScene,
    *,
    n_samples: int = 25,
    rng: np.random.Generator | None = None,
    reject: bool = False,
    upsample: int = 10,
    horizon: int | None = None,
) -> PlannedPaths:
    """The least-cost path and MaxEnt samples of a learned cost on a scene's graph.

    Parameters
    ----------
    weights : array of float, shape (D,)
        Learned weights (``MultiSceneMaxEntIOC.weights_``).
    scene : SceneGraph
        The scene's graph (from :func:`scene_graph`, demonstrations not needed).
    task_scene : TaskScene
        The same scene, for the task metrics.
    n_samples : int
        Paths sampled from the learned distribution (0: least-cost path only; paper 002 uses 25).
    rng : numpy.random.Generator, optional
        Needed when ``n_samples > 0``.
    reject : bool
        Keep in ``accepted`` only the samples that are collision-free and complete the task (paper
        001's rejection by the task criteria); otherwise every sample is accepted.
    upsample : int
        Interpolation factor from graph paths to trajectories.
    horizon : int, optional
        The model's horizon.

    Returns
    -------
    PlannedPaths
    """
    check_param("plan_paths", "n_samples", n_samples, int, 0, None, closed="left")
    check_param("plan_paths", "upsample", upsample, int, 1, None, closed="left")
    if not isinstance(scene, SceneGraph) or not isinstance(task_scene, TaskScene):
        raise InvalidParameterError("plan_paths needs a SceneGraph and its TaskScene.")
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (scene.n_features,) or not np.all(np.isfinite(w)):
        raise InvalidParameterError(
            f"weights must be a finite array of shape ({scene.n_features},); got shape {w.shape}."
        )
    if n_samples and not isinstance(rng, np.random.Generator):
        raise InvalidParameterError("plan_paths needs rng=numpy.random.default_rng(...) to sample.")
    graph, _, costs = scene.edge_costs(w)
    positions = scene.positions()
    best = most_likely_path(graph, costs, scene.start_node, scene.goal_node, horizon)
    best_q = _to_trajectory(positions, best, upsample)
    samples: list[np.ndarray] = []
    if n_samples:
        soft = soft_cost_to_go(graph, costs, scene.goal_node, horizon)
        samples = sample_paths(
            graph, costs, scene.start_node, scene.goal_node, n_samples, rng, horizon, values=soft
        )
    trajs = [_to_trajectory(positions, p, upsample) for p in samples]
    metrics = [evaluate_trajectory(task_scene, q) for q in trajs]
    accepted = [i for i, m in enumerate(metrics) if m.success or not reject]
    return PlannedPaths(best, best_q, evaluate_trajectory(task_scene, best_q), samples, trajs,
                        metrics, accepted)  # fmt: skip


def cost_along(
    weights: Any, task_scene: TaskScene, q: Any, groups: tuple[HistogramGroup, ...] = DEFAULT_GROUPS
) -> np.ndarray:
    """Learned cost ``w . f(q_t)`` of every point of a joint trajectory ``q`` (T, n), shape (T,)."""
    feats = task_scene.features(np.asarray(q, dtype=np.float64), groups=groups)
    return feats.costs(weights)
