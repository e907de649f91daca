"""The report of ``hioc reproduce manipulation``: tables beside paper 002's Table 1, and figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hioc.runs.protocol import markdown_table
from hioc.verdicts import plus_minus
from hioc.worlds.arm.features import DEFAULT_GROUPS

__all__ = ["PAPER_TABLE1", "figures", "group_table", "markdown"]

PAPER_TABLE1 = {
    "approach": {"Human": (0.5, 33), "CHOMP + Obstacle avoidance": (0.4, 57),
                 "Least Cost graph path": (5.1, 45)},
    "move_can": {"Human": (1.9, 9.4), "CHOMP + Obstacle avoidance": (0.1, 13.0),
                 "Least Cost graph path": (8.9, 10.8)},
    "laptop": {"Human": (2.7, 7.4, 2.1), "CHOMP + Obstacle avoidance": (12.9, 18.2, 17.3),
               "Least Cost graph path": (12.8, 9.9, 11.1)},
}  # fmt: skip
"""Paper 002, Table 1 (in collision %, then wrong side % / normal deviation deg / above laptop %)."""


def _pm(mean: float, se: float, digits: int = 1) -> str:
    return plus_minus(mean, se, digits)


def group_table(weights: Any) -> list[list[Any]]:
    """Rows (group, bins, cheapest bin, dearest bin, spread) of the weights by histogram group.

    Within a group exactly one bin is active at every node, so only differences of weights inside a
    group matter (a constant added to a group moves into the constant feature): the spread
    ``max - min`` says how much the group shapes the cost.
    """
    w = np.asarray(weights, dtype=float)
    rows, lo = [], 0
    for g in DEFAULT_GROUPS:
        part = w[lo : lo + g.n_bins]
        labels = g.labels()
        rows.append([g.quantity, g.n_bins, labels[int(np.argmin(part))].split(" in ")[-1],
                     labels[int(np.argmax(part))].split(" in ")[-1],
                     float(part.max() - part.min()) if g.n_bins > 1 else float(part[0])])  # fmt: skip
        lo += g.n_bins
    return rows


def _metric_cells(task: str, s: dict[str, float]) -> list[str]:
    cells = [_pm(s["in_collision_pct"], s["in_collision_pct_se"])]
    if task.startswith("approach"):
        cells.append(_pm(s["wrong_side_pct"], s["wrong_side_pct_se"]))
    else:
        cells.append(_pm(s["normal_deviation_deg"], s["normal_deviation_deg_se"]))
        if task == "laptop":
            cells.append(_pm(s["above_electronics_pct"], s["above_electronics_pct_se"]))
    return [*cells, f"{s['success_pct']:.0f}"]


def _l2_cell(h: dict, c: Any) -> str:
    if "l2_constant" not in h:
        return f"{h.get('l2', c.l2):g}"
    spare = " (constant spared)" if h.get("spares_constant") else ""
    return f"{h['l2']:g}{spare} / {h['l2_constant']:g}"


def _l2_text(c: Any) -> str:
    grid = getattr(c, "l2_grid", "")
    if grid:
        return (f"l2 from {{{grid}}} (the constant-only model also 0, 0.001, 0.01) by "
                f"{c.cv_folds}-fold cross-validation over the training scenes")  # fmt: skip
    return f"l2 = {c.l2}"


def markdown(result: Any) -> str:
    """The whole report."""
    c = result.config
    lines = [
        "# Learning manipulation costs over many scenes (paper 002, Sec. 3.1 and 4)",
        "",
        f"Tasks: {c.tasks}. {c.n_scenes} scenes a task (one demonstration each, four simulated "
        f"users), 70/30 split; every scene its own roadmap of M = {c.n_nodes:,} nodes, k = {c.k} "
        f"(paper: 210,000 and 15); MaxEnt IOC (Eq. 4) over all training scenes from random "
        f"weights, {_l2_text(c)}, at most {c.max_iter} L-BFGS iterations; {c.n_samples} samples a test "
        "scene, rejected by the task criteria (paper 001). Seed "
        f"{c.seed}.",
        "",
        "## Held-out log-likelihood of the test demonstrations (projected, Eq. 3)",
        "",
        "Mean log-probability per test demonstration under the learned model and under the model "
        "with only the constant feature (both fitted on the same training scenes, each with its L2 "
        "strength, and for the learned model whether the L2 spares the constant weight, chosen by "
        "the same cross-validation over the training scenes), and their paired "
        "difference (mean ± standard error over the test scenes); the verdict is hioc.verdicts."
        "best_of over the test scenes (paired one-sided t-test, level 0.05).",
        "",
    ]
    rows = []
    for t in result.tasks:
        h = t["heldout"]
        rows.append([t["task"], t["n_train"], t["n_test"], _pm(*h["model"], 2),
                     _pm(*h["constant"], 2), _pm(*h["difference"], 2),
                     f"{h['model_wins']}/{t['n_test']}", _l2_cell(h, c),
                     h.get("verdict", ""),
                     f"{t['fit']['n_iter']} ({'converged' if t['fit']['converged'] else 'stopped'})"])  # fmt: skip
    lines += [markdown_table(["task", "train", "test", "learned", "constant only",
                              "difference", "learned better", "l2 (learned / constant)", "verdict",
                              "fit iterations"],
                             rows), ""]  # fmt: skip
    from hioc.experiments.manipulation_table1_report import markdown as table1_markdown

    lines += table1_markdown(result)
    lines += [
        "## Naive baselines and rejection sampling on the test scenes",
        "",
        "Mean ± standard error over the test scenes; success = collision-free and completes the "
        "task (paper 001's criteria, fixed thresholds): the human, the straight line, a "
        "collision-only planner (the demonstrators' optimiser with smoothness and clearance only), "
        "the least-cost graph path and the first sample meeting the task criteria. Paper 002's "
        "numbers (real PR2/WAM data) are given below each table for orientation.",
        "",
    ]
    for t in result.tasks:
        task = t["task"]
        head = ["method", "in collision (%)"]
        head += (["wrong side (%)"] if task.startswith("approach")
                 else ["normal dev. (deg)"] + (["above laptop (%)"] if task == "laptop" else []))  # fmt: skip
        head.append("success (%)")
        body = [[name, *_metric_cells(task, s)] for name, s in t["metrics"].items()]
        lines += [f"### {task}", "", markdown_table(head, body), ""]
        paper = PAPER_TABLE1["approach" if task.startswith("approach") else task]
        lines.append("Paper 002: " + "; ".join(f"{k} {v}" for k, v in paper.items()) + ".")
        if t.get("accepted_samples"):
            lines.append(f"Samples meeting the task criteria: {_pm(*t['accepted_samples'])} of "
                         f"{c.n_samples} a scene.")  # fmt: skip
        lines.append("")
    lines += ["## Learned cost along demonstrated vs straight-line paths", "",
              "Mean learned cost per trajectory point on the test scenes (mean ± s.e.).", ""]  # fmt: skip
    rows = [[t["task"], _pm(*t["cost_per_point"]["demonstration"], 2),
             _pm(*t["cost_per_point"]["straight line"], 2),
             f"{t['cost_per_point']['demo_cheaper']}/{t['n_test']}"] for t in result.tasks]  # fmt: skip
    lines += [markdown_table(["task", "demonstration", "straight line", "demo cheaper"], rows), ""]
    lines += ["## Learned weights by histogram group", "",
              "Spread = largest minus smallest weight among a group's bins (one bin of every group "
              "is active at every node, so only the differences within a group shape the cost).", ""]  # fmt: skip
    for t in result.tasks:
        lines += [f"### {t['task']}", "", markdown_table(
            ["group", "bins", "cheapest bin", "dearest bin", "spread"], group_table(t["weights"])), ""]  # fmt: skip
    return "\n".join(lines)


def figures(result: Any, out_dir: Path) -> list[Path]:
    """``weights.png`` (weights by group, one row of panels a task), ``cost_profile.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hioc.experiments.manipulation_table1_report import figures as table1_figures

    paths = table1_figures(result, out_dir)
    tasks = result.tasks
    groups = DEFAULT_GROUPS
    fig, axes = plt.subplots(len(tasks), 1, figsize=(14, 3.2 * len(tasks)), squeeze=False)
    colours = plt.cm.tab20(np.linspace(0, 1, len(groups)))
    for ax, t in zip(axes[:, 0], tasks, strict=True):
        w = np.asarray(t["weights"])
        lo, ticks = 0, []
        for gi, g in enumerate(groups):
            x = np.arange(lo, lo + g.n_bins)
            ax.bar(x, w[lo : lo + g.n_bins], color=colours[gi], width=0.85)
            ticks.append(lo + (g.n_bins - 1) / 2)
            lo += g.n_bins
            ax.axvline(lo - 0.5, color="0.85", lw=0.6)
        ax.set_xticks(ticks)
        ax.set_xticklabels([g.quantity for g in groups], fontsize=7, rotation=45, ha="right",
                           rotation_mode="anchor")  # fmt: skip
        ax.set_ylabel("weight")
        ax.set_title(f"{t['task']}: learned weights, bins of each histogram group left to right "
                     "(low to high value)", fontsize=9)  # fmt: skip
        ax.set_xlim(-1, lo)
    fig.tight_layout()
    p = out_dir / "weights.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, t in zip(axes[0], tasks, strict=True):
        for name, style in (("demonstration", "-"), ("straight line", "--")):
            y = np.asarray(t["cost_profile"][name])
            ax.plot(np.linspace(0, 1, y.size), y, style, label=name)
        ax.set_title(f"{t['task']} (first test scene)", fontsize=9)
        ax.set_xlabel("fraction of the trajectory")
        ax.set_ylabel("learned cost per point")
        ax.legend(fontsize=7)
    fig.tight_layout()
    p = out_dir / "cost_profile.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
