"""Paper 001's Table 1: graph paths + waypoint inverse LQR on withheld and random arm scenes.

The layered hybrid IOC of paper 001, end to end.

For every task (approach-right, approach-left, can-moving = ``move_can``): ``n_scenes`` learning
scenes with one demonstration each by the four simulated users
(:func:`hioc.experiments.manipulation_data.make_demonstrations`) and every scene's roadmap
with the Eq. 3 projection of its demonstration
(:func:`~hioc.experiments.manipulation_data.build_scene_graphs`), built once. Then
``n_trials`` random trials, each:

1. a fresh random 70/30 split of the scenes;
2. the graph layer: MaxEnt IOC over the training scenes' graphs from random weights
   (:class:`hioc.estimators.manipulation.MultiSceneMaxEntIOC`);
3. the LQR layer: :class:`hioc.lqr.WaypointLQR` fitted on the training demonstrations, each paired
   with the waypoints of a graph path of its scene (``lqr_paths``: the projection of the
   demonstration, or the least-cost path of the learned graph cost as in the paper);
4. on every withheld scene and on ``n_random`` fresh random scenes (random boxes, start, goal and
   target; :func:`hioc.worlds.arm.make_task_scene`): the least-cost graph path and ``n_paths``
   paths sampled from the learned distribution; **with LQR**: ``n_lqr_samples`` LQR samples
   around each path, the first that meets the task criteria (rejection with the a-priori
   thresholds); **without LQR**: the same graph paths interpolated 10x, the first that meets them.
   The chosen trajectory is scored by paper 001's criteria: collision-free, completes the task
   (withheld scenes: at least as well as the withheld demonstration; random scenes: fixed
   thresholds), overall success.

Rates are per trial; the tables give their mean and standard error over the trials. The
comparison with and without LQR is a paired test over the trials (:func:`hioc.verdicts.best_of`).
See docs/layered.md.
"""

from __future__ import annotations

import json
import pickle
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hioc._progress import progress_bar
from hioc._validation import check_choice, check_param
from hioc.errors import InvalidParameterError
from hioc.estimators.manipulation import MultiSceneMaxEntIOC, SceneGraph
from hioc.experiments.layered_scene import METHODS, WITH_LQR, WITHOUT_LQR, evaluate_scene
from hioc.experiments.manipulation_data import build_scene_graphs, make_demonstrations
from hioc.lqr import WaypointLQR
from hioc.parallel import check_cluster_fields, map_in_order, open_executor
from hioc.runs.protocol import RunResult
from hioc.worlds.arm import TASKS, TaskScene, make_task_scene, summarize
from hioc.worlds.arm.layered import (
    lqr_demonstration,
    path_waypoints,
)
from hioc.worlds.arm.learning import plan_paths

__all__ = [
    "METHODS",
    "WITHOUT_LQR",
    "WITH_LQR",
    "Config",
    "LayeredResult",
    "evaluate_scene",
    "fit_lqr_layer",
    "prepare",
    "run",
    "run_task",
    "scene_data",
    "trial_split",
]


@dataclass(frozen=True)
class Config:
    """Settings of the layered-IOC experiment (paper 001, Table 1).

    Attributes
    ----------
    tasks : str
        Comma-separated task names (paper 001: approach_right, approach_left, move_can).
    n_scenes : int
        Scenes with one demonstration each per task, split 70/30 in every trial (paper: 4 users x
        16 = 64).
    n_trials : int
        Random trials (splits, fits, random scenes) averaged over (paper: 6).
    n_random : int
        Random scenes per trial (paper: 20).
    n_nodes : int
        Roadmap nodes of every scene (paper: 210,000).
    k : int
        Neighbours of every roadmap node (paper: 15).
    knn_eps : float
        0: the exact k nearest neighbours (the paper's); ``> 0``: an approximate k-NN search whose
        j-th neighbour is at most ``1 + knn_eps`` times as far as the true j-th
        (:func:`hioc.neighbours.knn_query`).
    n_paths : int
        Graph paths sampled from the learned distribution on every scene, besides the least-cost
        path.
    n_lqr_samples : int
        LQR trajectories sampled around every graph path.
    horizon : int
        LQR time steps T (trajectories of T + 1 points; the demonstrations have 30 points).
    duration : float
        Length of the motion in seconds; the LQR time step is ``duration / horizon``.
    lqr_paths : str
        Waypoints of the LQR training data: ``"projection"`` (each training demonstration's Eq. 3
        projection onto its scene's graph) or ``"least_cost"`` (the least-cost path of the learned
        graph cost in its scene, paper 001's "least-cost graph trajectories post learning").
    max_iter : int
        L-BFGS iterations of the graph-layer fit.
    lqr_max_iter : int
        Iterations of the LQR fit (L-BFGS; it stops earlier on its tolerance).
    lqr_l2 : float
        L2 strength of the LQR fit (:class:`hioc.lqr.WaypointLQR`'s ``l2``, whitened units).
    collision_step : float
        The task criteria are checked at points no more than this many radians apart in any
        joint (:func:`hioc.worlds.arm.layered.densify`), for every trajectory scored and every
        candidate of the rejection; 0 checks only the trajectory's own points.
    l2 : float
        L2 regularisation of the graph-layer weights.
    demo_iter : int
        L-BFGS-B iterations of every simulated demonstration.
    folder : str
        Where scenes, graphs and graph-layer fits are kept ("" for a temporary folder, removed
        afterwards). A folder from an earlier run with the same settings is reused.
    workers : int
        Run the demonstrations, the scene graphs, the graph-layer fits and the scenes' evaluation
        on a Dask LocalCluster of this many worker processes (0: in this process); the results
        are those of a serial run (docs/distributed.md).
    scheduler : str or None
        Address of a running Dask scheduler to run on instead; its workers must read ``folder``
        at the same path.
    seed : int
    """

    tasks: str = "approach_right,approach_left,move_can"
    n_scenes: int = 64
    n_trials: int = 6
    n_random: int = 20
    n_nodes: int = 210_000
    k: int = 15
    knn_eps: float = 0.0
    n_paths: int = 10
    n_lqr_samples: int = 10
    horizon: int = 29
    duration: float = 1.0
    lqr_paths: str = "projection"
    max_iter: int = 200
    lqr_max_iter: int = 500
    lqr_l2: float = 1.0
    collision_step: float = 0.02
    l2: float = 0.1
    demo_iter: int = 80
    folder: str = ""
    workers: int = 0
    scheduler: str | None = None
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """Can-moving only, 5 scenes of 600 nodes, 3 trials with 2 random scenes each."""
        return cls(tasks="move_can", n_scenes=5, n_trials=3, n_random=2, n_nodes=600, k=8,
                   n_paths=3, n_lqr_samples=4, max_iter=10, lqr_max_iter=20,
                   demo_iter=8)  # fmt: skip

    def __post_init__(self) -> None:
        owner = "layered.Config"
        for name in ("n_nodes", "k", "max_iter", "lqr_max_iter", "demo_iter", "n_trials"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "n_scenes", self.n_scenes, int, 3, None, closed="left")
        check_param(owner, "horizon", self.horizon, int, 2, None, closed="left")
        check_param(owner, "n_lqr_samples", self.n_lqr_samples, int, 1, None, closed="left")
        for name in ("n_random", "n_paths"):
            check_param(owner, name, getattr(self, name), int, 0, None, closed="left")
        check_param(owner, "duration", self.duration, float, 0.0, None)
        check_param(owner, "l2", self.l2, float, 0.0, None, closed="left")
        check_param(owner, "knn_eps", self.knn_eps, float, 0.0, None, closed="left")
        check_cluster_fields(owner, self.scheduler, self.workers)
        check_param(owner, "lqr_l2", self.lqr_l2, float, 0.0, None, closed="left")
        check_param(owner, "collision_step", self.collision_step, float, 0.0, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")
        check_choice(owner, "lqr_paths", self.lqr_paths, ("projection", "least_cost"))
        if not self.task_list:
            raise InvalidParameterError("The 'tasks' field of layered.Config names no task.")
        for t in self.task_list:
            if t not in TASKS:
                raise InvalidParameterError(
                    f"The 'tasks' field of layered.Config names {t!r}; choose from "
                    f"{', '.join(TASKS)} (comma-separated)."
                )

    @property
    def task_list(self) -> list[str]:
        """The task names."""
        return [t.strip() for t in self.tasks.split(",") if t.strip()]

    @property
    def dt(self) -> float:
        """The LQR time step."""
        return self.duration / self.horizon


# -------------------------------------------------------------------------------------- the cache


def _cached(path: Path, key: dict[str, Any], build: Any) -> Any:
    """``build()``, pickled at ``path`` with ``key``; reused while the key matches."""
    stamp = json.dumps(key, sort_keys=True)
    if path.exists():
        try:
            with path.open("rb") as fh:
                saved_key, value = pickle.load(fh)
            if saved_key == stamp:
                return value
        except (OSError, pickle.UnpicklingError, EOFError, ValueError):
            pass  # unreadable or from another version: rebuild
    value = build()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".partial")
    with tmp.open("wb") as fh:
        pickle.dump((stamp, value), fh)
    tmp.replace(path)
    return value


def _demo_key(config: Config, task: str) -> dict[str, Any]:
    return {"task": task, "seed": config.seed, "n_scenes": config.n_scenes,
            "demo_iter": config.demo_iter}  # fmt: skip


def _data_key(config: Config, task: str) -> dict[str, Any]:
    key = {"task": task, "seed": config.seed, "n_scenes": config.n_scenes,
           "n_nodes": config.n_nodes, "k": config.k, "demo_iter": config.demo_iter}  # fmt: skip
    if config.knn_eps:  # exact graphs keep the keys they had before the option
        key["knn_eps"] = config.knn_eps
    return key


# ------------------------------------------------------------------------------------ one scene


# ------------------------------------------------------------------------------------- one trial


def trial_split(config: Config, task: str, n: int, t: int) -> tuple[list[int], list[int]]:
    """Trial ``t``'s random 70/30 split of a task's ``n`` scenes: (train, test) indices, sorted."""
    order = np.random.default_rng([config.seed, list(TASKS).index(task), 2, t]).permutation(n)
    n_train = max(1, min(n - 1, round(0.7 * n)))
    return sorted(order[:n_train].tolist()), sorted(order[n_train:].tolist())


def fit_lqr_layer(
    config: Config,
    train: list[int],
    scenes: list[TaskScene],
    demos: list[Any],
    graphs: list[SceneGraph],
    weights: np.ndarray | None,
) -> WaypointLQR:
    """The LQR layer of a trial: :class:`~hioc.lqr.WaypointLQR` on the ``train`` demonstrations.

    Each is paired with the waypoints of ``config.lqr_paths``: its own Eq. 3 projection
    (``weights`` unused, may be None) or the least-cost path of the graph cost ``weights``.
    """
    if config.lqr_paths == "least_cost" and weights is None:
        raise InvalidParameterError(
            "fit_lqr_layer with lqr_paths='least_cost' needs the graph layer's weights; got None."
        )
    data = []
    for i in train:
        if config.lqr_paths == "projection":
            nodes = graphs[i].paths[0]
        else:
            nodes = plan_paths(weights, graphs[i], scenes[i], n_samples=0).least_cost
        waypoints = path_waypoints(graphs[i].positions(), nodes)
        data.append(lqr_demonstration(scenes[i], demos[i].q, waypoints, horizon=config.horizon,
                                      dt=config.dt))  # fmt: skip
    return WaypointLQR(max_iter=config.lqr_max_iter, l2=config.lqr_l2, progress=False).fit(data)


def _evaluate(*call: Any) -> dict[str, Any]:
    """:func:`evaluate_scene` of one scene (``call``: its arguments, ``keep`` last)."""
    return evaluate_scene(*call[:-1], keep=call[-1])


def _trial(
    task: str,
    t: int,
    config: Config,
    root: Path,
    data: tuple[list[TaskScene], list[Any], list[SceneGraph]],
    progress: bool,
    executor: Any = None,
) -> dict[str, Any]:
    scenes, demos, graphs = data
    tid = list(TASKS).index(task)
    train, test = trial_split(config, task, len(scenes), t)
    key = _trial_key(config, task, t)
    clock = time.perf_counter()

    def fit_graph_layer() -> dict[str, Any]:
        model = MultiSceneMaxEntIOC(l2=config.l2, max_iter=config.max_iter,
                                    random_state=config.seed * 1000 + t, progress=progress,
                                    executor=executor).fit([graphs[i] for i in train])  # fmt: skip
        return {"weights": model.weights_, "loss": model.loss_, "n_iter": model.n_iter_,
                "converged": model.converged_}  # fmt: skip

    fit = _cached(root / task / f"trial{t}" / "graph_fit.pkl", key, fit_graph_layer)
    weights = np.asarray(fit["weights"])
    t_graph = time.perf_counter() - clock

    rscenes, rgraphs = _random_scenes(task, t, config, root, progress, executor)
    clock = time.perf_counter()
    lqr = fit_lqr_layer(config, train, scenes, demos, graphs, weights)
    t_lqr = time.perf_counter() - clock
    clock = time.perf_counter()
    results: dict[str, list[dict[str, Any]]] = {"test": [], "random": []}
    jobs = [("test", scenes[i], graphs[i], demos[i].q, i) for i in test]
    jobs += [
        ("random", rs, rg, None, j) for j, (rs, rg) in enumerate(zip(rscenes, rgraphs, strict=True))
    ]
    # Every scene on its own random stream: the same results whatever runs them, and in what order.
    calls = [
        (ts, g, weights, lqr, config, np.random.default_rng([config.seed, tid, 4, t, kind == "random", j]),
         ref, t == 0 and kind == "test" and j == test[0])
        for kind, ts, g, ref, j in jobs
    ]  # fmt: skip
    with progress_bar(total=len(jobs), desc=f"{task} trial {t}: scenes", enabled=progress) as bar:
        done = map_in_order(_evaluate, calls, executor, done=lambda: bar.update(1))
    for (kind, *_), result in zip(jobs, done, strict=True):
        results[kind].append(result)
    example = results["test"][0].pop("example", None)
    if example is not None:
        example["scene"] = scenes[test[0]]
    out: dict[str, Any] = {
        "trial": t,
        "n_train": len(train),
        "n_test": len(test),
        "graph_fit": {k: v for k, v in fit.items() if k != "weights"},
        "lqr_fit": _lqr_summary(lqr),
        "seconds": {
            "graph_fit": t_graph,
            "lqr_fit": t_lqr,
            "evaluation": time.perf_counter() - clock,
        },
        "example": example,
    }
    for kind, rows in results.items():
        if not rows:
            continue
        names = [m for m in (*METHODS, "human") if m in rows[0]["metrics"]]
        out[kind] = {
            "summary": {m: summarize(r["metrics"][m] for r in rows) for m in names},
            "graph_accepted": float(np.mean([r["graph_accepted"] for r in rows])),
            "lqr_accepted_least_cost": float(np.mean([r["lqr_accepted_least_cost"] for r in rows])),
            "lqr_tried": float(np.mean([r["lqr_tried"] for r in rows])),
            "path_nodes": float(np.mean([r["path_nodes"] for r in rows])),
            "waypoint_gap": {
                k: float(np.nanmean([r["waypoint_gap"][k] for r in rows]))
                for k in ("lqr_mean", "straight_line")
            },
        }
    return out


def _lqr_summary(lqr: WaypointLQR) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in ("n_iter_", "converged_", "loss_", "grad_norm_", "moment_residual_"):
        value = getattr(lqr, name, None)
        if value is not None:
            out[name.rstrip("_")] = value
    return out


def scene_data(
    task: str, config: Config, root: Path, progress: bool = False, executor: Any = None
) -> tuple[list[TaskScene], list[Any], list[SceneGraph]]:
    """The task's learning scenes, demonstrations and graphs, cached under ``root``.

    Built on the first call (demonstrations in ``root/task/demos.pkl``, graphs and their list in
    ``root/task/data.pkl``), reopened by every later call with the same settings.
    """
    tid = list(TASKS).index(task)

    def demonstrate() -> tuple[list[TaskScene], list[Any]]:
        return make_demonstrations(
            task, config.n_scenes, np.random.default_rng([config.seed, tid, 0]),
            demo_iter=config.demo_iter, progress=progress, executor=executor,
        )  # fmt: skip

    def build() -> tuple[list[TaskScene], list[Any], list[SceneGraph]]:
        # The demonstrations do not depend on the roadmap: kept apart, reused at any graph size.
        scenes, demos = _cached(root / task / "demos.pkl", _demo_key(config, task), demonstrate)
        graphs = build_scene_graphs(task, scenes, demos, root, np.random.default_rng(
            [config.seed, tid, 1]), n_nodes=config.n_nodes, k=config.k, knn_eps=config.knn_eps,
            progress=progress, executor=executor)  # fmt: skip
        return scenes, demos, graphs

    return _cached(root / task / "data.pkl", _data_key(config, task), build)


def _trial_key(config: Config, task: str, t: int) -> dict[str, Any]:
    return {**_data_key(config, task), "trial": t, "max_iter": config.max_iter, "l2": config.l2,
            "n_random": config.n_random}  # fmt: skip


def _random_scenes(
    task: str, t: int, config: Config, root: Path, progress: bool, executor: Any = None
) -> tuple[list[TaskScene], list[SceneGraph]]:
    """Trial ``t``'s random scenes and their graphs (cached under ``root``)."""
    tid = list(TASKS).index(task)

    def build() -> tuple[list[TaskScene], list[SceneGraph]]:
        rng = np.random.default_rng([config.seed, tid, 3, t])
        rs = [make_task_scene(task, rng=rng) for _ in range(config.n_random)]
        return rs, build_scene_graphs(task, rs, None, root / task / f"trial{t}", rng,
                                      n_nodes=config.n_nodes, k=config.k,
                                      knn_eps=config.knn_eps, progress=progress,
                                      prefix="random", executor=executor)  # fmt: skip

    path = root / task / f"trial{t}" / "random.pkl"
    return _cached(path, _trial_key(config, task, t), build)


def prepare(config: Config, *, progress: bool = True) -> None:
    """Build ``config.folder``'s scenes, demonstrations and graphs (learning and random) alone.

    No fit and no evaluation: a later :func:`run` with the same settings reuses all of it.
    """
    if not config.folder:
        raise InvalidParameterError(
            "layered.prepare needs Config.folder (where the scenes are kept); got ''."
        )
    root = Path(config.folder)
    executor = open_executor(scheduler=config.scheduler, workers=config.workers)
    try:
        for task in config.task_list:
            scene_data(task, config, root, progress, executor)
            for t in range(config.n_trials):
                _random_scenes(task, t, config, root, progress, executor)
    finally:
        if executor is not None:
            executor.shutdown()


def run_task(
    task: str, config: Config, root: Path, *, progress: bool = False, executor: Any = None
) -> dict[str, Any]:
    """Every trial of one task (see the module docstring); returns a dict."""
    clock = time.perf_counter()
    data = scene_data(task, config, root, progress, executor)
    t_data = time.perf_counter() - clock
    trials = [_trial(task, t, config, root, data, progress, executor)
              for t in range(config.n_trials)]  # fmt: skip
    return {
        "task": task,
        "n_scenes": config.n_scenes,
        "mean_nodes": float(np.mean([g.n_nodes for g in data[2]])),
        "mean_edges": float(np.mean([g.n_edges for g in data[2]])),
        "users": [d.user for d in data[1]],
        "seconds_data": t_data,
        "trials": trials,
    }


# ----------------------------------------------------------------------------------- the result


@dataclass
class LayeredResult(RunResult):
    """Per-task, per-trial results of :func:`run` (see :mod:`hioc.experiments.layered_report`)."""

    config: Config
    tasks: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        from hioc.experiments.layered_report import rows, verdicts

        tasks = [{k: v for k, v in t.items() if k != "trials"} for t in self.tasks]
        for t, full in zip(tasks, self.tasks, strict=True):
            t["trials"] = [{k: v for k, v in tr.items() if k != "example"} for tr in full["trials"]]
        return {"config": asdict(self.config), "seconds": self.seconds, "rows": rows(self),
                "verdicts": [v.to_dict() for v in verdicts(self)], "tasks": tasks}  # fmt: skip

    def to_markdown(self) -> str:
        from hioc.experiments.layered_report import markdown

        return markdown(self)

    def figures(self, out_dir: Path) -> list[Path]:
        from hioc.experiments.layered_report import figures

        return figures(self, out_dir)


def run(config: Config, *, progress: bool = True) -> LayeredResult:
    """Run every task of ``config``."""
    own = not config.folder
    root = Path(tempfile.mkdtemp(prefix="hioc-layered-")) if own else Path(config.folder)
    clock = time.perf_counter()
    executor = open_executor(scheduler=config.scheduler, workers=config.workers)
    try:
        out = LayeredResult(config)
        for task in config.task_list:
            out.tasks.append(run_task(task, config, root, progress=progress, executor=executor))
        out.seconds = time.perf_counter() - clock
        return out
    finally:
        if executor is not None:
            executor.shutdown()
        if own:
            shutil.rmtree(root, ignore_errors=True)
