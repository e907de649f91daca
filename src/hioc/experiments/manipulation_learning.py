"""Paper 002, Sec. 3.1 and 4: learn manipulation costs from demonstrations over many arm scenes.

For every task (L/R approach, move-can, laptop): ``n_scenes`` random scenes in which the naive
answers fail (:func:`hioc.worlds.arm.learning_scenes.make_learning_scene`), one demonstration per
scene by one of four simulated users with hidden preferences
(:mod:`hioc.worlds.arm.demonstrators`), a 70/30 split of the scenes, and then paper 002's pipeline:

1. every scene's own roadmap from its start and goal (Algorithm 1: M nodes, k neighbours, m = 21),
   the ~100 histogram features of its nodes and the Eq. 3 projection of its demonstration
   (:func:`hioc.worlds.arm.learning.scene_graph`), kept on disk;
2. MaxEnt IOC (Eq. 4) over all training scenes at once from random weights to convergence
   (:class:`hioc.estimators.manipulation.MultiSceneMaxEntIOC`), and the constant-feature model;
3. on the test scenes: held-out log-likelihood of the projected demonstrations under both models
   (per task, mean and standard error of the paired difference), and paths from the learned cost:
   the least-cost graph path and 25 samples with rejection by the task criteria (paper 001),
   interpolated 10x, scored by the task metrics of Table 1 beside the demonstrations, the straight
   line and a collision-only planner;
4. inspection: the learned weights grouped by the 16 histogram groups (table and plot), and the
   learned cost along the demonstrations against the straight lines.

The full run is the paper's size (M = 210,000, k = 15, 50 scenes a task); ``--quick`` is a tiny one
for CI. See docs/manipulation.md for what the full run costs on a 2-core machine.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.errors import InvalidParameterError
from hioc.estimators.manipulation import MultiSceneMaxEntIOC, SceneGraph
from hioc.estimators.selection import select_l2
from hioc.experiments.manipulation_data import build_scene_graphs, make_demonstrations
from hioc.experiments.manipulation_local_ioc import local_ioc_task
from hioc.experiments.manipulation_table1 import Table1Collector, Table1Settings
from hioc.parallel import check_cluster_fields, fit_callback, map_in_order, open_executor
from hioc.runs.protocol import RunResult
from hioc.verdicts import best_of, mean_se
from hioc.worlds.arm import TASKS, TaskScene, evaluate_trajectory, summarize
from hioc.worlds.arm.demonstrators import collision_only_trajectory
from hioc.worlds.arm.features import DEFAULT_GROUPS
from hioc.worlds.arm.learning import cost_along, plan_paths

__all__ = [
    "Config",
    "ManipulationResult",
    "check_l2_grid",
    "check_tasks",
    "heldout_likelihood",
    "run",
    "run_task",
]


def check_l2_grid(owner: str, text: str) -> list[float]:
    """The L2 strengths of a Config's comma-separated ``l2_grid`` field (empty: none).

    Raises
    ------
    InvalidParameterError
        Anything but comma-separated non-negative finite numbers.
    """
    try:
        grid = [float(v) for v in text.split(",") if v.strip()]
    except (ValueError, AttributeError):
        grid = None
    if grid is None or any(not np.isfinite(v) or v < 0 for v in grid):
        raise InvalidParameterError(
            f"The 'l2_grid' field of {owner} must be comma-separated non-negative numbers or "
            f"empty; got {text!r}."
        )
    return grid


def check_tasks(owner: str, text: str) -> list[str]:
    """The task names of a Config's comma-separated ``tasks`` field.

    Raises
    ------
    InvalidParameterError
        A name that is not one of :data:`hioc.worlds.arm.TASKS`.
    """
    names = [t.strip() for t in text.split(",") if t.strip()]
    for t in names:
        if t not in TASKS:
            raise InvalidParameterError(
                f"The 'tasks' field of {owner} names {t!r}; choose from {', '.join(TASKS)} "
                "(comma-separated)."
            )
    return names


@dataclass(frozen=True)
class Config:
    """Settings of the manipulation-learning experiment.

    Attributes
    ----------
    tasks : str
        Comma-separated task names.
    n_scenes : int
        Scenes (one demonstration each) per task; 70 % train, 30 % test (paper: about 50).
    n_nodes, k : int
        Roadmap size of every scene (paper 002: 210,000 and 15).
    knn_eps : float
        0: every node joined to its exact k nearest neighbours (the paper's). ``> 0``: an
        approximate k-NN search whose j-th neighbour is at most ``1 + knn_eps`` times as far as
        the true j-th (:func:`hioc.neighbours.knn_query`); 0.5 takes 0.38 of the exact search's CPU
        at 210,000 nodes and keeps 97.7 % of its edges (docs/benchmarks.md).
    n_samples : int
        Paths sampled from the learned distribution on every test scene (paper 002: 25).
    max_iter : int
        L-BFGS iterations of each fit (to convergence if it gets there first).
    l2 : float
        L2 regularisation of the weights when ``l2_grid`` is empty.
    l2_grid : str
        Comma-separated L2 strengths; the learned and the constant-feature model each use the one
        with the best cross-validated log-likelihood over the *training* scenes (``cv_folds``
        folds of whole scenes, :func:`hioc.estimators.selection.select_l2`; see
        :func:`heldout_likelihood`). "" uses ``l2`` for both.
    cv_folds : int
        Folds of that cross-validation.
    demo_iter : int
        L-BFGS-B iterations of every simulated demonstration.
    n_waypoints : int
        Free waypoints of the CHOMP and LTO trajectories on the test scenes (Table 1).
    n_random : int
        Starts of CHOMP and LTO + random: the straight line and ``n_random - 1`` random smooth
        perturbations of it (the same for both).
    lto_iter, chomp_iter : int
        Iterations of LTO and CHOMP (paper 002: 100 and 200).
    local_ioc_tasks : str
        Comma-separated tasks on which locally-optimal IOC (Sec. 4.3) runs ("" for none).
    local_ioc_iter : int
        Its iterations (each runs LTO on every one of its training scenes).
    local_ioc_scenes : int
        Training scenes it uses (the first ones of the split).
    local_ioc_starts : int
        Random starts besides the straight line of its "random starts" version.
    folder : str
        Where the scene graphs and the demonstrations are written ("" for a temporary folder,
        removed afterwards); a rerun with the same folder and settings opens what was built before
        instead of building it again (``scene_graph(..., cache=True)``,
        ``make_demonstrations(..., folder=)``).
    workers : int
        Run the demonstrations, the scene graphs, the fits and the test scenes on a Dask
        LocalCluster of this many worker processes (0: in this process); each worker loads the
        scenes from ``folder`` itself (docs/distributed.md). The results are those of a serial
        run.
    scheduler : str or None
        Address of a running Dask scheduler to fit on instead; its workers must read ``folder``
        at the same path (a shared file system).
    seed : int
    """

    tasks: str = "approach_right,approach_left,move_can,laptop"
    n_scenes: int = 50
    n_nodes: int = 210_000
    k: int = 15
    knn_eps: float = 0.0
    n_samples: int = 25
    max_iter: int = 200
    l2: float = 0.1
    l2_grid: str = "0.1,1,10"
    cv_folds: int = 3
    demo_iter: int = 80
    n_waypoints: int = 38
    n_random: int = 5
    lto_iter: int = 100
    chomp_iter: int = 200
    local_ioc_tasks: str = "laptop"
    local_ioc_iter: int = 15
    local_ioc_scenes: int = 10
    local_ioc_starts: int = 4
    folder: str = ""
    workers: int = 0
    scheduler: str | None = None
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """One task, 3 scenes of 600 nodes (seconds). 3 scenes (the fewest) and 4 iterations of
        each demonstration (were 4 and 8 until 2026-12-22, for the test suite's time: 9.4 -> 5.7
        CPU s; 2 training scenes and 1 test scene still run every step, as 3 and 1 did)."""
        return cls(tasks="laptop", n_scenes=3, n_nodes=600, k=8, n_samples=3, max_iter=10,
                   demo_iter=4, n_waypoints=10, n_random=2, lto_iter=10, chomp_iter=20,
                   local_ioc_iter=2, local_ioc_scenes=2, local_ioc_starts=1, l2_grid="0.1,1",
                   cv_folds=3)  # fmt: skip

    def __post_init__(self) -> None:
        owner = "manipulation.Config"
        for name in ("n_scenes", "n_nodes", "k", "max_iter", "demo_iter", "n_waypoints",
                     "n_random", "lto_iter", "chomp_iter", "local_ioc_iter",
                     "local_ioc_scenes", "local_ioc_starts"):  # fmt: skip
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "n_scenes", self.n_scenes, int, 3, None, closed="left")
        check_param(owner, "n_samples", self.n_samples, int, 0, None, closed="left")
        check_param(owner, "l2", self.l2, float, 0.0, None, closed="left")
        check_param(owner, "knn_eps", self.knn_eps, float, 0.0, None, closed="left")
        check_param(owner, "cv_folds", self.cv_folds, int, 2, None, closed="left")
        check_l2_grid(owner, self.l2_grid)
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")
        check_cluster_fields(owner, self.scheduler, self.workers)
        check_tasks(owner, self.tasks)
        check_tasks(owner, self.local_ioc_tasks)

    @property
    def l2_values(self) -> list[float]:
        """The L2 strengths of ``l2_grid``."""
        return check_l2_grid("manipulation.Config", self.l2_grid)

    @property
    def task_list(self) -> list[str]:
        """The task names."""
        return check_tasks("manipulation.Config", self.tasks)

    @property
    def local_ioc_list(self) -> list[str]:
        """The tasks of locally-optimal IOC."""
        return check_tasks("manipulation.Config", self.local_ioc_tasks)

    @property
    def table1_settings(self) -> Table1Settings:
        """How CHOMP and LTO run on the test scenes."""
        return Table1Settings(n_waypoints=self.n_waypoints, n_random=self.n_random,
                              lto_iterations=self.lto_iter, chomp_iterations=self.chomp_iter)  # fmt: skip


CONSTANT_L2_EXTRA = (0.0, 0.001, 0.01)
"""L2 strengths the constant-feature model may choose besides ``Config.l2_grid``."""


def heldout_likelihood(
    train: list[SceneGraph],
    test: list[SceneGraph],
    config: Config,
    *,
    progress: bool = False,
    executor: Any = None,
    l2_constant: float | None = None,
    spare_constant: bool = False,
) -> dict[str, Any]:
    """The learned and the constant-feature model on the training scenes, scored on the test ones.

    Both are regularised MaxEnt models whose settings are chosen by the same cross-validation
    over the *training* scenes only (``config.cv_folds`` folds of whole scenes,
    :func:`hioc.estimators.selection.select_l2`); the test scenes are seen once, at the end:

    * the constant-feature model: the constant weight alone, its L2 strength from
      ``config.l2_grid`` together with :data:`CONSTANT_L2_EXTRA` (0, 0.001, 0.01): its
      maximum-likelihood fit (l2 = 0) is among the choices, since the cross-validation put it at
      the smallest strength of the usual grid on every task (an L2 on that one weight can keep the
      path distribution from collapsing onto the fewest-hop paths, where the maximum-likelihood
      weight runs off to infinity; the cross-validation decides);
    * the learned model: all features, its L2 strength from ``config.l2_grid`` and, as a second
      choice, whether the L2 spares the constant weight (``unpenalized=[D - 1]``: shrink towards the
      constant-feature model) or penalises it like the rest (shrink towards zero cost).

    With ``config.l2_grid == ""`` there is no cross-validation: the learned model uses
    ``config.l2`` (sparing the constant weight if ``spare_constant``), the constant model
    ``l2_constant`` (default: ``config.l2``).
    Both start from random weights (``config.seed``) and run to convergence (at most
    ``config.max_iter`` iterations).

    Returns the ``heldout`` record of :func:`run_task`: mean ± s.e. of the test log-likelihoods of
    both models and of their paired difference (one value a test demonstration), how many test
    demonstrations the learned model explains better, the verdict of
    :func:`hioc.verdicts.best_of` (paired, higher is better), the chosen settings and the
    cross-validation tables, plus ``fit``, ``constant_weight`` and the fitted ``_model`` and
    ``_const``.
    """
    d = train[0].n_features
    kw = {"max_iter": config.max_iter, "random_state": config.seed, "progress": progress}
    grid = config.l2_values
    cv: dict[str, Any] = {}
    l2, spare = config.l2, spare_constant
    l2_const = config.l2 if l2_constant is None else l2_constant
    if grid:
        folds = {"n_folds": config.cv_folds}
        tables = {
            "penalise every weight": select_l2(train, grid, **folds, **kw),
            "spare the constant": select_l2(train, grid, **folds, unpenalized=[d - 1], **kw),
        }
        const_grid = sorted(set(grid) | set(CONSTANT_L2_EXTRA))
        const_table = select_l2(train, const_grid, **folds, active=[d - 1], **kw)
        form = max(tables, key=lambda name: float(np.max(tables[name].mean_loglik)))
        l2, spare, l2_const = (
            tables[form].best_l2,
            form == "spare the constant",
            const_table.best_l2,
        )
        cv = {name: t.to_dict() for name, t in tables.items()}
        cv["constant only"] = const_table.to_dict()
    model = MultiSceneMaxEntIOC(
        **kw, l2=l2, unpenalized=[d - 1] if spare else None, executor=executor
    ).fit(train, callback=fit_callback(executor, progress, "learned"))
    const = MultiSceneMaxEntIOC(**kw, l2=l2_const, active=[d - 1], executor=executor).fit(
        train, callback=fit_callback(executor, progress, "constant only")
    )
    ll_model, ll_const = model.log_likelihood(test), const.log_likelihood(test)
    diff = ll_model - ll_const
    ranking = best_of({"learned": ll_model, "constant only": ll_const}, lower_is_better=False,
                      rel_margin=0.0)  # fmt: skip
    verdict = (
        f"{ranking.winner} is better" if ranking.winner
        else ("undetermined (too few test scenes)" if not ranking.tied else "tie")
    )  # fmt: skip
    return {
        "model": mean_se(ll_model),
        "constant": mean_se(ll_const),
        "difference": mean_se(diff),
        "model_wins": int(np.sum(diff > 0)),
        "per_scene": diff.tolist(),
        "l2": l2,
        "spares_constant": spare,
        "l2_constant": l2_const,
        "cv": cv or None,
        "verdict": verdict,
        "verdict_rule": ranking.rule,
        "p_value": ranking.p_values.get(
            "constant only" if ranking.best_mean == "learned" else "learned"
        ),
        "constant_weight": float(const.weights_[-1]),
        "fit": {
            "loss": model.loss_,
            "n_iter": model.n_iter_,
            "converged": model.converged_,
            "const_loss": const.loss_,
            "const_converged": const.converged_,
        },
        "_model": model,
        "_const": const,
    }


def run_task(
    task: str, config: Config, root: Path, *, progress: bool = False, executor: Any = None
) -> dict[str, Any]:
    """Everything for one task (see the module docstring); returns a JSON-able dict."""
    rng = np.random.default_rng([config.seed, list(TASKS).index(task)])
    n = config.n_scenes
    scenes, demos = make_demonstrations(task, n, rng, demo_iter=config.demo_iter, progress=progress,
                                        folder=root if config.folder else None,
                                        executor=executor)  # fmt: skip
    order = rng.permutation(n)
    n_train = max(1, min(n - 1, round(0.7 * n)))
    train, test = sorted(order[:n_train].tolist()), sorted(order[n_train:].tolist())
    graphs = build_scene_graphs(task, scenes, demos, root, rng, n_nodes=config.n_nodes,
                                k=config.k, knn_eps=config.knn_eps, progress=progress,
                                cache=bool(config.folder), executor=executor)  # fmt: skip
    seen = len(getattr(executor, "iterations", []))
    held = heldout_likelihood([graphs[i] for i in train], [graphs[i] for i in test], config,
                              progress=progress, executor=executor)  # fmt: skip
    model = held.pop("_model")
    held.pop("_const")
    workers = getattr(executor, "iterations", [])[seen:]

    # Task metrics and Table 1 on the test scenes: one task per scene on the executor, each on its
    # own random streams (so that the results do not depend on how many workers share them).
    t = list(TASKS).index(task)
    jobs = [(scenes[i], demos[i].q, graphs[i], model.weights_, config, [config.seed, t, 15, i])
            for i in test]  # fmt: skip
    done = map_in_order(_test_scene, jobs, executor)
    rows: dict[str, list] = {k: [d["rows"][k] for d in done] for k in done[0]["rows"]}
    table1 = done[0]["table1"]
    for d in done[1:]:
        table1.extend(d["table1"])
    accepted = [d["accepted"] for d in done]
    cost_demo = [d["cost_demo"] for d in done]
    cost_line = [d["cost_line"] for d in done]
    local = None
    if task in config.local_ioc_list:
        local = local_ioc_task(scenes, [dm.q for dm in demos], train, test, model.weights_,
                               config.table1_settings, n_scenes=config.local_ioc_scenes,
                               max_iter=config.local_ioc_iter, n_random=config.local_ioc_starts,
                               seed=config.seed, progress=progress,
                               executor=executor)  # fmt: skip
    example = test[0]
    ts = scenes[example]
    profile = {
        "demonstration": cost_along(model.weights_, ts, demos[example].q).tolist(),
        "straight line": cost_along(model.weights_, ts, ts.straight_line(demos[example].q.shape[0])).tolist(),
    }  # fmt: skip
    return {
        "task": task,
        "n_train": len(train),
        "n_test": len(test),
        "users": [demos[i].user for i in range(n)],
        "mean_nodes": float(np.mean([g.n_nodes for g in graphs])),
        "mean_edges": float(np.mean([g.n_edges for g in graphs])),
        "projected_nodes": float(np.mean([len(g.paths[0]) for g in graphs])),
        "weights": model.weights_.tolist(),
        "constant_weight": held.pop("constant_weight"),
        "fit": held.pop("fit"),
        "heldout": held,
        "metrics": {k: summarize(v) for k, v in rows.items()},
        "accepted_samples": mean_se(accepted) if accepted else None,
        "cost_per_point": {
            "demonstration": mean_se(cost_demo),
            "straight line": mean_se(cost_line),
            "demo_cheaper": int(np.sum(np.array(cost_demo) < np.array(cost_line))),
        },
        "cost_profile": profile,
        "table1": table1.result(),
        "local_ioc": local,
        **({"workers": workers} if executor is not None else {}),
    }


def _test_scene(
    ts: TaskScene, q: np.ndarray, graph: SceneGraph, weights: np.ndarray, config: Config,
    seed: list[int],
) -> dict[str, Any]:  # fmt: skip
    """Every method of the task metrics and of Table 1 on one test scene (a worker's task).

    ``seed`` names the scene's random streams: the graph paths sampled from the learned
    distribution draw from ``seed + [0]``, Table 1's random starts from ``seed + [1]``.
    """
    line = ts.straight_line(q.shape[0])
    plan = plan_paths(weights, graph, ts, n_samples=config.n_samples,
                      rng=np.random.default_rng([*seed, 0]), reject=True)  # fmt: skip
    rows = {
        "human": evaluate_trajectory(ts, q),
        "straight line": evaluate_trajectory(ts, line),
        "collision-only planner": evaluate_trajectory(
            ts, collision_only_trajectory(ts, max_iter=config.demo_iter)
        ),
        "least-cost graph path": plan.least_cost_metrics,
        "graph samples + rejection": evaluate_trajectory(ts, plan.best),
    }
    table1 = Table1Collector(ts.task.name, config.table1_settings,
                             np.random.default_rng([*seed, 1]))  # fmt: skip
    table1.add(ts, weights, plan, q)
    return {
        "rows": rows,
        "table1": table1,
        "accepted": len(plan.accepted),
        "cost_demo": float(cost_along(weights, ts, q).mean()),
        "cost_line": float(cost_along(weights, ts, line).mean()),
    }


@dataclass
class ManipulationResult(RunResult):
    """Per-task results of :func:`run` (see :mod:`hioc.experiments.manipulation_report`)."""

    config: Config
    tasks: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        from hioc.experiments.manipulation_table1_report import rows

        return {"config": asdict(self.config), "rows": rows(self), "tasks": self.tasks}

    def to_markdown(self) -> str:
        from hioc.experiments.manipulation_report import markdown

        return markdown(self)

    def figures(self, out_dir: Path) -> list[Path]:
        from hioc.experiments.manipulation_report import figures

        return figures(self, out_dir)


def run(config: Config, *, progress: bool = True) -> ManipulationResult:
    """Run every task of ``config``."""
    own = not config.folder
    root = Path(tempfile.mkdtemp(prefix="hioc-manip-")) if own else Path(config.folder)
    executor = open_executor(scheduler=config.scheduler, workers=config.workers)
    try:
        out = ManipulationResult(config)
        for task in config.task_list:
            out.tasks.append(run_task(task, config, root, progress=progress, executor=executor))
        return out
    finally:
        if executor is not None:
            executor.shutdown()
        if own:
            shutil.rmtree(root, ignore_errors=True)


GROUP_NAMES = [g.quantity for g in DEFAULT_GROUPS]
"""The 16 histogram groups, in feature order."""
