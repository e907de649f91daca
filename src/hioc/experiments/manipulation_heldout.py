"""Held-out likelihood of arm demonstrations: the learned cost against the constant-feature model.

Issue 14's likelihood claim alone, without the planning and Table 1 parts of ``hioc reproduce
manipulation`` (which cost more than the fits at small graph sizes), so that it can run on more
scenes and larger graphs. For every task: the same scenes, users, demonstrations and 70/30 split as
``hioc reproduce manipulation`` with the same ``n_scenes``, ``demo_iter`` and ``seed``; every
scene's own graph (Algorithm 1) and the Eq. 3 projection of its demonstration; both models with
every setting chosen by cross-validation over the training scenes
(:func:`hioc.experiments.manipulation_learning.heldout_likelihood`); the paired difference of their
log-likelihoods on the test scenes with its standard error and the verdict of
:func:`hioc.verdicts.best_of`.

Beside it, what could limit the margin, each measured, none used to choose anything:

* ``train``: the same difference on the training scenes (in sample): what the features can express
  on these projections at all;
* ``per_user``: the test differences split by the simulated user who demonstrated;
* ``projection``: the task metric of the demonstrations, of their Eq. 3 projections (interpolated
  10x) and of the straight line on the test scenes: how much of what the users did survives the
  projection onto a graph of this size;
* ``preference``: the task's measure (tilt, wrong side, above the laptop) at the nodes the
  projected demonstrations enter against its expectation under each fitted model
  (:mod:`hioc.experiments.manipulation_heldout_checks`): does the projected data carry the
  users' preference beyond what path length alone (the constant model) gives?
* ``per_node``: the difference divided by the projected path's node count;
* ``larger_nodes``: optionally the whole comparison again on the same scenes, demonstrations and
  split with larger graphs (cross-validation included);
* CPU seconds of the fits and of one gradient per training scene (for the cost of larger runs).

    hioc reproduce manipulation-heldout --n-scenes 50 --n-nodes 2000 --k 10
    hioc reproduce manipulation-heldout --quick
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.estimators.manipulation import SceneGraph, multi_scene_objective
from hioc.experiments.manipulation_data import build_scene_graphs, make_demonstrations
from hioc.experiments.manipulation_heldout_checks import preference_check
from hioc.experiments.manipulation_learning import check_l2_grid, check_tasks, heldout_likelihood
from hioc.planning import sample_paths, soft_cost_to_go
from hioc.runs.protocol import RunResult, markdown_table
from hioc.verdicts import mean_se, plus_minus
from hioc.worlds.arm import TASKS, TaskScene, evaluate_trajectory
from hioc.worlds.arm.demonstrators import USERS
from hioc.worlds.arm.tasks import interpolate

__all__ = ["Config", "HeldoutResult", "run", "run_task"]


@dataclass(frozen=True)
class Config:
    """Settings of the held-out likelihood comparison.

    Attributes
    ----------
    tasks : str
        Comma-separated task names.
    n_scenes : int
        Scenes (one demonstration each) per task; 70 % train, 30 % test (paper: about 50).
    n_nodes, k : int
        Roadmap size of every scene (paper 002: 210,000 and 15).
    larger_nodes, larger_k : int
        A second, larger roadmap size run on the same scenes, demonstrations and split (0: none).
    well_specified : bool
        Also run the control in which the data fit the model: on the same graphs and split, each
        scene's demonstration replaced by a path sampled from the MaxEnt distribution of the
        learned weights, then the whole comparison (cross-validation included) again.
    max_iter : int
        L-BFGS iterations of each fit (to convergence if it gets there first).
    l2 : float
        L2 strength of the learned model (and of the constant model unless ``l2_constant`` is
        set) when ``l2_grid`` is empty.
    l2_constant : float
        L2 strength of the constant model when ``l2_grid`` is empty (negative: ``l2``).
    spare_constant : bool
        When ``l2_grid`` is empty: the learned model's L2 spares the constant weight.
    l2_grid : str
        Comma-separated L2 strengths chosen from by cross-validation over the training scenes.
    cv_folds : int
    demo_iter : int
        L-BFGS-B iterations of every simulated demonstration.
    folder : str
        Where the scene graphs and the demonstrations are kept ("" for a temporary folder); a
        rerun with the same folder and settings reopens them.
    seed : int
    """

    tasks: str = "approach_right,approach_left,move_can,laptop"
    n_scenes: int = 50
    n_nodes: int = 2_000
    k: int = 10
    larger_nodes: int = 0
    larger_k: int = 15
    well_specified: bool = False
    max_iter: int = 200
    l2: float = 0.1
    l2_constant: float = -1.0
    spare_constant: bool = False
    l2_grid: str = "0.1,1,10"
    cv_folds: int = 3
    demo_iter: int = 30
    folder: str = ""
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """One task, 6 scenes of 300 nodes, l2 fixed (no cross-validation): a second or two."""
        return cls(tasks="laptop", n_scenes=6, n_nodes=300, k=6, max_iter=6, l2_grid="",
                   demo_iter=3)  # fmt: skip

    def __post_init__(self) -> None:
        owner = "manipulation_heldout.Config"
        for name in ("n_nodes", "k", "max_iter", "demo_iter", "larger_k"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "n_scenes", self.n_scenes, int, 6, None, closed="left")
        check_param(owner, "larger_nodes", self.larger_nodes, int, 0, None, closed="left")
        check_param(owner, "l2", self.l2, float, 0.0, None, closed="left")
        check_param(owner, "l2_constant", self.l2_constant, float, None, None)
        check_param(owner, "cv_folds", self.cv_folds, int, 2, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")
        check_l2_grid(owner, self.l2_grid)
        check_tasks(owner, self.tasks)

    @property
    def l2_values(self) -> list[float]:
        """The L2 strengths of ``l2_grid``."""
        return check_l2_grid("manipulation_heldout.Config", self.l2_grid)

    @property
    def task_list(self) -> list[str]:
        """The task names."""
        return check_tasks("manipulation_heldout.Config", self.tasks)


def _fixed(config: Config) -> dict[str, Any]:
    """The settings of both models without cross-validation (used when ``l2_grid`` is empty)."""
    const = None if config.l2_constant < 0 else config.l2_constant
    return {"l2_constant": const, "spare_constant": config.spare_constant}


def _mean_se(x: Any) -> list[float]:
    return list(mean_se(x, finite_only=True))  # a JSON pair


def _task_metric(task: str, ts: TaskScene, q: np.ndarray) -> float:
    """The task's Table 1 measure: wrong side (%), above the laptop (%) or tilt (deg)."""
    m = evaluate_trajectory(ts, q)
    if task.startswith("approach"):
        return m.wrong_side_pct
    return m.above_electronics_pct if task == "laptop" else m.normal_deviation_deg


METRIC_NAME = {"approach_right": "wrong side (%)", "approach_left": "wrong side (%)",
               "move_can": "normal deviation (deg)", "laptop": "above laptop (%)"}  # fmt: skip


def _compare(
    task: str, scenes: list[TaskScene], demos: list, graphs: list[SceneGraph],
    train: list[int], test: list[int], config: Config,
) -> dict[str, Any]:  # fmt: skip
    """Both models on one graph size, with the diagnostics of the module docstring."""
    tr, te = [graphs[i] for i in train], [graphs[i] for i in test]
    w = np.random.default_rng(config.seed).uniform(0.5, 1.5, tr[0].n_features)
    multi_scene_objective(w, tr[:1])  # compiled kernels loaded before the timing
    t0 = time.process_time()
    multi_scene_objective(w, tr)
    grad_cpu = (time.process_time() - t0) / len(tr)
    t0 = time.process_time()
    held = heldout_likelihood(tr, te, config, **_fixed(config))  # type: ignore[arg-type]
    fit_cpu = time.process_time() - t0
    model, const = held.pop("_model"), held.pop("_const")
    d_train = model.log_likelihood(tr) - const.log_likelihood(tr)
    diff = np.asarray(held["per_scene"])
    nodes = np.array([len(graphs[i].paths[0]) for i in test], dtype=float)
    users = [demos[i].user for i in test]
    per_user = {u.name: {"n": int(sum(v == u.name for v in users)),
                         "difference": _mean_se([d for d, v in zip(diff, users, strict=True)
                                                 if v == u.name])} for u in USERS}  # fmt: skip
    proj = {"demonstration": [], "projection": [], "straight line": []}
    for i in test:
        ts, g = scenes[i], graphs[i]
        path = g.paths[0]
        q_proj = interpolate(np.asarray(g.positions()[path]), max(2, 10 * (len(path) - 1) + 1))
        proj["demonstration"].append(_task_metric(task, ts, demos[i].q))
        proj["projection"].append(_task_metric(task, ts, q_proj))
        proj["straight line"].append(_task_metric(task, ts, ts.straight_line(demos[i].q.shape[0])))
    weights = {"constant model": const.weights_, "learned model": model.weights_}
    preference = {"test": preference_check(task, scenes, demos, graphs, test, weights),
                  "train": preference_check(task, scenes, demos, graphs, train, weights)}  # fmt: skip
    control = (
        _well_specified(graphs, train, test, model, const, config)
        if config.well_specified
        else None
    )
    return {
        "well_specified": control,
        "n_nodes": graphs[0].n_nodes,
        "mean_edges": float(np.mean([g.n_edges for g in graphs])),
        "projected_nodes": _mean_se([len(g.paths[0]) for g in graphs]),
        "heldout": held,
        "train": {"difference": _mean_se(d_train), "model_wins": int(np.sum(d_train > 0))},
        "per_node": _mean_se(diff / nodes),
        "per_user": per_user,
        "projection": {"metric": METRIC_NAME[task], **{k: _mean_se(v) for k, v in proj.items()}},
        "preference": preference,
        "cpu": {"gradient_per_scene_s": grad_cpu, "fits_s": fit_cpu},
    }


def _well_specified(
    graphs: list[SceneGraph], train: list[int], test: list[int], model: Any, const: Any,
    config: Config,
) -> dict[str, Any]:  # fmt: skip
    """The comparison again with demonstrations drawn from the learned model itself.

    ``truth`` is the test log-likelihood of the drawn paths under the weights that drew them minus
    the constant model's (fitted to the real demonstrations): the margin a perfect fit would have.
    """
    w = model.weights_
    rng = np.random.default_rng([config.seed, 99])
    drawn = []
    for g in graphs:
        graph, _, costs = g.edge_costs(w)
        soft = soft_cost_to_go(graph, costs, g.goal_node)
        (path,) = sample_paths(graph, costs, g.start_node, g.goal_node, 1, rng, values=soft)
        drawn.append(dataclasses.replace(g, paths=(np.asarray(path, dtype=np.int64),)))
    tr, te = [drawn[i] for i in train], [drawn[i] for i in test]
    held = heldout_likelihood(tr, te, config, **_fixed(config))  # type: ignore[arg-type]
    held.pop("_model"), held.pop("_const")
    const_fit = const.log_likelihood(te)
    return {"heldout": held, "truth_minus_constant": _mean_se(model.log_likelihood(te) - const_fit),
            "projected_nodes": _mean_se([len(g.paths[0]) for g in drawn])}  # fmt: skip


def run_task(task: str, config: Config, root: Path, *, progress: bool = False) -> dict[str, Any]:
    """One task at ``config.n_nodes`` (and ``config.larger_nodes``): a JSON-able dict."""
    # The random stream of hioc reproduce manipulation's run_task: the same scenes, demonstrations,
    # split and graphs for the same n_scenes, demo_iter, n_nodes, k and seed.
    rng = np.random.default_rng([config.seed, list(TASKS).index(task)])
    n = config.n_scenes
    t0 = time.process_time()
    scenes, demos = make_demonstrations(task, n, rng, demo_iter=config.demo_iter, progress=progress,
                                        folder=root if config.folder else None)  # fmt: skip
    demo_cpu = time.process_time() - t0
    order = rng.permutation(n)
    n_train = max(1, min(n - 1, round(0.7 * n)))
    train, test = sorted(order[:n_train].tolist()), sorted(order[n_train:].tolist())
    out: dict[str, Any] = {"task": task, "n_train": len(train), "n_test": len(test),
                           "users": [d.user for d in demos], "demonstrations_cpu_s": demo_cpu,
                           "sizes": []}  # fmt: skip
    sizes = [(config.n_nodes, config.k, rng)]
    if config.larger_nodes:
        stream = np.random.default_rng([config.seed, list(TASKS).index(task), config.larger_nodes])
        sizes.append((config.larger_nodes, config.larger_k, stream))
    for m, k, stream in sizes:
        t0 = time.process_time()
        graphs = build_scene_graphs(task, scenes, demos, root / f"M{m}-k{k}", stream, n_nodes=m,
                                    k=k, progress=progress, cache=bool(config.folder))  # fmt: skip
        build_cpu = time.process_time() - t0
        part = _compare(task, scenes, demos, graphs, train, test, config)
        part["k"] = k
        part["cpu"]["build_per_scene_s"] = build_cpu / n
        out["sizes"].append(part)
    return out


@dataclass
class HeldoutResult(RunResult):
    """Per-task results of :func:`run`."""

    config: Config
    tasks: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"config": asdict(self.config), "tasks": self.tasks}

    def to_markdown(self) -> str:
        return markdown(self)


def _pm(v: list[float], digits: int = 2) -> str:
    return plus_minus(*v, digits)


def _settings(c: Config) -> str:
    """How the L2 strengths were set, for the report's first paragraph."""
    if c.l2_grid:
        return (f"l2 from {{{c.l2_grid}}} (the constant-only model also 0, 0.001, 0.01) by "
                f"{c.cv_folds}-fold cross-validation over the training scenes")  # fmt: skip
    const = c.l2 if c.l2_constant < 0 else c.l2_constant
    spare = ", sparing the constant weight" if c.spare_constant else ""
    return f"no cross-validation: l2 = {c.l2:g} for the learned model{spare}, {const:g} for the constant model"


def markdown(result: HeldoutResult) -> str:
    """The report: the claim's table, then the diagnostics."""
    c = result.config
    lines = [
        "# Held-out likelihood: learned cost vs the constant-feature model (issue 14)",
        "",
        f"{c.n_scenes} scenes a task (70/30 split), demonstrations by the four simulated users "
        f"(demo_iter = {c.demo_iter}); {_settings(c)}; at most {c.max_iter} L-BFGS "
        f"iterations; seed {c.seed}. Difference = learned - constant, nats a test demonstration, "
        "mean ± s.e. over the test scenes; verdict: hioc.verdicts.best_of (paired one-sided "
        "t-test, level 0.05).",
        "",
    ]
    head = ["task", "M", "k", "train/test", "learned", "constant only", "difference",
            "learned better", "p", "verdict", "l2 (learned / constant)", "in sample", "per node"]  # fmt: skip
    rows = []
    for t in result.tasks:
        for s in t["sizes"]:
            h = s["heldout"]
            spare = " (constant spared)" if h["spares_constant"] else ""
            p = h.get("p_value")
            rows.append([t["task"], f"{s['n_nodes']:,}", s["k"], f"{t['n_train']}/{t['n_test']}",
                         _pm(h["model"]), _pm(h["constant"]), _pm(h["difference"]),
                         f"{h['model_wins']}/{t['n_test']}",
                         "-" if p is None or not np.isfinite(p) else f"{p:.3f}", h["verdict"],
                         f"{h['l2']:g}{spare} / {h['l2_constant']:g}",
                         _pm(s["train"]["difference"]), _pm(s["per_node"], 3)])  # fmt: skip
    lines += [markdown_table(head, rows), "", "## What survives the projection (test scenes)", ""]
    rows = []
    for t in result.tasks:
        for s in t["sizes"]:
            p = s["projection"]
            rows.append([t["task"], f"{s['n_nodes']:,}", p["metric"], _pm(p["demonstration"], 1),
                         _pm(p["projection"], 1), _pm(p["straight line"], 1),
                         _pm(s["projected_nodes"], 1)])  # fmt: skip
    lines += [markdown_table(["task", "M", "measure", "demonstration", "its projection",
                              "straight line", "nodes per projected path"], rows), ""]  # fmt: skip
    lines += _preference_section(result)
    controls = [(t, s) for t in result.tasks for s in t["sizes"] if s.get("well_specified")]
    if controls:
        lines += ["## Control: demonstrations drawn from the learned model itself", "",
                  "Same graphs and split; every scene's demonstration replaced by one path sampled "
                  "from the MaxEnt distribution of the learned weights, then the same comparison "
                  "(cross-validation included). \"Truth\": the drawing weights minus the constant "
                  "model fitted to the real demonstrations, on the drawn test paths.", ""]  # fmt: skip
        rows = []
        for t, s in controls:
            ws = s["well_specified"]
            h = ws["heldout"]
            p = h.get("p_value")
            rows.append([t["task"], f"{s['n_nodes']:,}", _pm(h["difference"]),
                         f"{h['model_wins']}/{t['n_test']}",
                         "-" if p is None or not np.isfinite(p) else f"{p:.3f}", h["verdict"],
                         _pm(ws["truth_minus_constant"]), _pm(ws["projected_nodes"], 1)])  # fmt: skip
        lines += [markdown_table(["task", "M", "learned - constant", "learned better", "p",
                                  "verdict", "truth - constant", "nodes per drawn path"], rows),
                  ""]  # fmt: skip
    lines += ["## Test differences by user", ""]
    rows = [[t["task"], f"{s['n_nodes']:,}",
             *(f"{_pm(u['difference'])} (n = {u['n']})" for u in s["per_user"].values())]
            for t in result.tasks for s in t["sizes"]]  # fmt: skip
    lines += [markdown_table(["task", "M", *(u.name for u in USERS)], rows), ""]
    lines += ["## CPU seconds", ""]
    rows = [[t["task"], f"{s['n_nodes']:,}", f"{t['demonstrations_cpu_s']:.0f}",
             f"{s['cpu']['build_per_scene_s']:.2f}", f"{s['cpu']['gradient_per_scene_s']:.4f}",
             f"{s['cpu']['fits_s']:.0f}", s["heldout"]["fit"]["n_iter"]]
            for t in result.tasks for s in t["sizes"]]  # fmt: skip
    lines += [markdown_table(["task", "M", "demonstrations", "graph a scene", "gradient a scene",
                              "cross-validation + both fits", "final fit iterations"], rows)]  # fmt: skip
    return "\n".join(lines) + "\n"


def _preference_section(result: HeldoutResult) -> list[str]:
    """The table of :func:`hioc.experiments.manipulation_heldout_checks.preference_check`."""
    rows = []
    for t in result.tasks:
        for s in t["sizes"]:
            for part in ("train", "test"):
                p = s.get("preference", {}).get(part)
                if p is None:  # results written before the check existed
                    continue
                rows.append([t["task"], f"{s['n_nodes']:,}", f"{part} ({p['n']})", p["measure"],
                             _pm(p["users"], 1), _pm(p["projection"], 1),
                             _pm(p["constant model"], 1), _pm(p["learned model"], 1),
                             f"{_pm(p['projection - constant model'], 1)} "
                             f"({p['scenes below constant model']}/{p['n']} below)",
                             _pm(p["projection - learned model"], 1)])  # fmt: skip
    if not rows:
        return []
    head = ["task", "M", "scenes", "node measure", "users (trajectory points)",
            "projections (entered nodes)", "constant model (expected)", "learned model (expected)",
            "projections - constant", "projections - learned"]  # fmt: skip
    return ["## Does the projected data carry the task's preference?", "",
            "The task's measure at the nodes a path enters (start excluded), mean ± s.e. over the "
            "scenes: of the Eq. 3 projections, and in expectation under each fitted model's MaxEnt "
            "path distribution on the same graph. Projections - constant near 0: the projected "
            "data prefer nothing the constant model (path length alone) does not already give; "
            "the users' value (over their trajectory points) is what there was to keep.", "",
            markdown_table(head, rows), ""]  # fmt: skip


def run(config: Config, *, progress: bool = True) -> HeldoutResult:
    """Every task of ``config``."""
    own = not config.folder
    root = Path(tempfile.mkdtemp(prefix="hioc-manip-heldout-")) if own else Path(config.folder)
    try:
        out = HeldoutResult(config)
        for task in config.task_list:
            out.tasks.append(run_task(task, config, root, progress=progress))
        return out
    finally:
        if own:
            shutil.rmtree(root, ignore_errors=True)
