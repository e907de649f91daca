"""The report of ``hioc reproduce layered``: paper 001's Table 1 beside ours, the LQR ablation, figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hioc.runs.protocol import markdown_table
from hioc.verdicts import Verdict, best_of, mean_se, plus_minus

__all__ = ["PAPER_ABLATION", "PAPER_TABLE1", "figures", "markdown", "rows", "verdicts"]

PAPER_TABLE1 = {
    "approach_right": {"test": (93, 96, 90), "random": (96, 99, 96)},
    "approach_left": {"test": (98, 91, 88), "random": (90, 93, 86)},
    "move_can": {"test": (92, 70, 66), "random": (95, 58, 58)},
}
"""Paper 001, Table 1: (collision-free %, completes task %, overall success %) per task and set."""

PAPER_ABLATION = {"move_can": {"with LQR": 66, "without LQR": 45}}
"""Paper 001, Results: can-moving success with LQR smoothing against without (test scenes)."""

TASK_NAMES = {"approach_right": "Approach-Right", "approach_left": "Approach-Left",
              "move_can": "Can-Moving"}  # fmt: skip
SETS = {"test": "Test (withheld)", "random": "Random"}
RATES = ("collision_free_pct", "completes_task_pct", "success_pct")


def _methods() -> tuple[str, ...]:
    from hioc.experiments.layered import METHODS

    return METHODS


def _per_trial(task: dict[str, Any], kind: str, method: str, key: str) -> np.ndarray:
    return np.array([tr[kind]["summary"][method][key] for tr in task["trials"] if kind in tr])


def _pm(mean: float, se: float, digits: int = 0) -> str:
    return plus_minus(mean, se, digits)


def rows(result: Any) -> list[dict[str, Any]]:
    """One JSON row per task, scene set and method: rates as mean and s.e. over the trials."""
    out = []
    for task in result.tasks:
        for kind in SETS:
            if not any(kind in tr for tr in task["trials"]):
                continue
            present = task["trials"][0][kind]["summary"]
            for method in (*_methods(), "human"):
                if method not in present:
                    continue
                row: dict[str, Any] = {"task": task["task"], "set": kind, "method": method,
                                       "n_trials": len(task["trials"]),
                                       "scenes_per_trial": present[method]["n"]}  # fmt: skip
                for key in (*RATES, "in_collision_pct", "normal_deviation_deg",
                            "wrong_side_pct"):  # fmt: skip
                    mean, se = mean_se(_per_trial(task, kind, method, key))
                    row[key], row[f"{key}_se"] = mean, se
                paper = PAPER_TABLE1.get(task["task"], {}).get(kind)
                if paper is not None and method == _methods()[4]:
                    for key, value in zip(RATES, paper, strict=True):
                        row[f"paper_{key}"] = value
                if method == _methods()[2] and kind == "test" and task["task"] in PAPER_ABLATION:
                    row["paper_success_pct"] = PAPER_ABLATION[task["task"]]["without LQR"]
                out.append(row)
    return out


def verdicts(result: Any) -> list[Verdict]:
    """With against without LQR smoothing, per task and scene set: paired over the trials.

    Two comparisons: the paper's (LQR samples around every graph path with rejection, against the
    interpolated graph paths with rejection), and one candidate each (the LQR mean of the
    least-cost path against that path interpolated), which separates the smoothing from the
    larger number of candidates the first one rejects among.
    """
    methods = _methods()
    pairs = (
        (methods[4], methods[2], "LQR smoothing with rejection raises overall success over the "
         "interpolated graph paths with rejection", True),
        (methods[3], methods[1], "one candidate each: the LQR mean of the least-cost path "
         "succeeds more often than that path interpolated", False),
    )  # fmt: skip
    out = []
    for with_lqr, without, text, cite in pairs:
        for task in result.tasks:
            for kind in SETS:
                a = _per_trial(task, kind, with_lqr, "success_pct")
                b = _per_trial(task, kind, without, "success_pct")
                if a.size == 0:
                    continue
                ranking = best_of({"with LQR": a, "without LQR": b}, lower_is_better=False)
                paper = PAPER_ABLATION.get(task["task"]) if kind == "test" and cite else None
                claim = f"{TASK_NAMES.get(task['task'], task['task'])}, {SETS[kind]}: {text}"
                if paper:
                    claim += f" (paper: {paper['with LQR']}% vs {paper['without LQR']}%)"
                other = "without LQR" if ranking.best_mean == "with LQR" else "with LQR"
                evidence = (f"success % per trial, {with_lqr}: {np.round(a, 1).tolist()} (mean "
                            f"{a.mean():.1f}); {without}: {np.round(b, 1).tolist()} (mean "
                            f"{b.mean():.1f}); p = {ranking.p_values.get(other, float('nan')):.3g}")  # fmt: skip
                out.append(Verdict(claim, ranking.outcome_for("with LQR"), ranking.rule, evidence))
    return out


def markdown(result: Any) -> str:
    """Table 1 beside the paper's, the ablation, every method, the fits and the verdicts."""
    c = result.config
    methods = _methods()
    lines = [
        "# Paper 001, Table 1: layered hybrid IOC (graph layer + waypoint inverse LQR)",
        "",
        f"{len(result.tasks)} task(s), {c.n_scenes} scenes with one demonstration each a task, "
        f"{c.n_trials} random trials (70/30 split, fits, {c.n_random} random scenes each), roadmaps "
        f"of {c.n_nodes} nodes (k = {c.k}), {c.n_paths} sampled graph paths + the least-cost one a "
        f"scene, {c.n_lqr_samples} LQR samples a path, horizon T = {c.horizon}, LQR training "
        f"waypoints: {c.lqr_paths}, LQR L2 {getattr(c, 'lqr_l2', '-')}; task criteria checked at "
        f"points <= {getattr(c, 'collision_step', 0)} rad apart (0: the trajectory's own points). "
        f"Wall time {result.seconds:.0f} s.",
        "",
        "## Table 1 (with LQR: LQR samples around graph paths, first to meet the task criteria)",
        "",
        "Rates in % over the scenes of a trial, mean ± standard error over the trials; the paper's "
        "numbers (real WAM data, 210,000-node graphs) beside ours.",
        "",
    ]
    table = []
    for task in result.tasks:
        for kind in SETS:
            if not any(kind in tr for tr in task["trials"]):
                continue
            cells = [TASK_NAMES.get(task["task"], task["task"]), kind]
            paper = PAPER_TABLE1.get(task["task"], {}).get(kind, (None,) * 3)
            for key, p in zip(RATES, paper, strict=True):
                cells.append(_pm(*mean_se(_per_trial(task, kind, methods[4], key))))
                cells.append("-" if p is None else str(p))
            table.append(cells)
    lines.append(markdown_table(["task", "set", "collision-free", "paper", "completes task",
                                 "paper", "overall success", "paper"], table))  # fmt: skip
    lines += ["", "## With and without LQR smoothing (overall success %)", ""]
    abl = []
    for task in result.tasks:
        for kind in SETS:
            a = _per_trial(task, kind, methods[4], "success_pct")
            if a.size == 0:
                continue
            b = _per_trial(task, kind, methods[2], "success_pct")
            paper = PAPER_ABLATION.get(task["task"], {}) if kind == "test" else {}
            abl.append([TASK_NAMES.get(task["task"], task["task"]), kind, _pm(*mean_se(a)),
                        paper.get("with LQR", "-"), _pm(*mean_se(b)),
                        paper.get("without LQR", "-"), _pm(*mean_se(a - b))])  # fmt: skip
    lines.append(markdown_table(["task", "set", "with LQR", "paper", "without LQR", "paper",
                                 "difference"], abl))  # fmt: skip
    lines += ["", "## Verdicts", ""]
    for v in verdicts(result):
        lines.append(f"* **{v.claim}**: {v.outcome}. {v.evidence}. Rule: {v.rule}.")
    lines += ["", "## Every method", "",
              "Mean ± s.e. over the trials of the per-trial rates (%); on the withheld scenes "
              "'completes task' uses the withheld demonstration's own values as thresholds, "
              "'human' is that demonstration scored against them.", ""]  # fmt: skip
    for task in result.tasks:
        for kind in SETS:
            if not any(kind in tr for tr in task["trials"]):
                continue
            present = task["trials"][0][kind]["summary"]
            body = []
            for m in (*methods, "human"):
                if m in present:
                    body.append([m, *(_pm(*mean_se(_per_trial(task, kind, m, key)))
                                      for key in (*RATES, "in_collision_pct"))])  # fmt: skip
            lines += [f"### {TASK_NAMES.get(task['task'], task['task'])}, {SETS[kind]}", ""]
            lines.append(markdown_table(["method", "collision-free", "completes task",
                                         "success", "points in collision"], body))  # fmt: skip
            acc = [(tr[kind]["graph_accepted"], tr[kind]["lqr_accepted_least_cost"],
                    tr[kind]["lqr_tried"], tr[kind]["path_nodes"]) for tr in task["trials"]]  # fmt: skip
            g, lq, tried, nodes = (np.mean(x) for x in zip(*acc, strict=True))
            lines += ["", f"Graph paths meeting the criteria: {100 * g:.0f} %; LQR samples around "
                      f"the least-cost path meeting them: {100 * lq:.0f} %; LQR samples scored a "
                      f"scene: {tried:.1f}; nodes a graph path: {nodes:.1f}."]  # fmt: skip
            gaps = [tr[kind].get("waypoint_gap") for tr in task["trials"]]
            if all(gaps):
                lqr_gap = np.mean([x["lqr_mean"] for x in gaps])
                line_gap = np.mean([x["straight_line"] for x in gaps])
                lines += [f"Mean joint-space distance (rad) to the least-cost path's waypoints at "
                          f"their times: LQR mean {lqr_gap:.3f}, straight line {line_gap:.3f}."]  # fmt: skip
            lines.append("")
    lines += ["## Fits and time", ""]
    fits = []
    for task in result.tasks:
        for tr in task["trials"]:
            gf, lf, sec = tr["graph_fit"], tr["lqr_fit"], tr["seconds"]
            fits.append([task["task"], tr["trial"], tr["n_train"], tr["n_test"],
                         f"{gf['n_iter']} ({'converged' if gf['converged'] else 'not converged'})",
                         ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                   for k, v in lf.items()) or "-",
                         f"{sec['graph_fit']:.0f} / {sec['lqr_fit']:.1f} / "
                         f"{sec['evaluation']:.0f}"])  # fmt: skip
    lines.append(markdown_table(["task", "trial", "train", "test", "graph fit iterations",
                                 "LQR fit", "seconds: graph fit / LQR fit / evaluation"],
                                fits))  # fmt: skip
    return "\n".join(lines)


def _hand(arm: Any, q: np.ndarray) -> np.ndarray:
    from hioc.worlds.arm.kinematics import link_frames

    return link_frames(arm, np.asarray(q))[0][:, -1, :3, 3]


def figures(result: Any, out_dir: Path) -> list[Path]:
    """``lqr_samples_<task>.png`` (LQR samples around a graph path) and ``table1.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    methods = _methods()
    paths = []
    for task in result.tasks:
        ex = task["trials"][0]["example"]
        ts, samples, mean = ex["scene"], np.asarray(ex["samples"]), np.asarray(ex["mean"])
        path, times = np.asarray(ex["graph_path"]), np.asarray(ex["times"])
        horizon = mean.shape[0] - 1
        t_path = np.concatenate([[0], times, [horizon]])
        demo = ex["reference"]
        moving = np.argsort(-np.ptp(path, axis=0))[:3]
        fig = plt.figure(figsize=(13, 7.5))
        grid = fig.add_gridspec(2, 6)
        for col, j in enumerate(moving):
            ax = fig.add_subplot(grid[0, 2 * col : 2 * col + 2])
            for s in samples:
                ax.plot(s[:, j], color="tab:blue", alpha=0.35, lw=0.8)
            ax.plot(mean[:, j], color="tab:blue", lw=2.2, label="LQR mean")
            ax.plot(
                t_path, path[:, j], "o--", color="tab:red", ms=5, label="graph path (waypoints)"
            )
            if demo is not None:
                td = np.linspace(0, horizon, len(demo))
                ax.plot(td, demo[:, j], color="tab:green", lw=1.6, label="withheld demonstration")
            ax.plot([], [], color="tab:blue", alpha=0.35, lw=0.8, label="LQR samples")
            ax.set_xlabel("time step")
            ax.set_ylabel(f"joint {j + 1} angle (rad)")
            ax.set_title(f"joint {j + 1}", fontsize=9)
            if col == 0:
                ax.legend(fontsize=7)
        hand_path, hand_samples = _hand(ts.arm, path), [_hand(ts.arm, s) for s in samples]
        chosen = _hand(ts.arm, ex["chosen"][methods[4]])
        for col, (a, b, name) in enumerate(((0, 1, "top view (x, y)"), (1, 2, "side view (y, z)"))):
            ax = fig.add_subplot(grid[1, 3 * col : 3 * col + 3])
            for box in ts.scene.objects:
                corners = box.corners() if hasattr(box, "corners") else None
                if corners is None:
                    continue
                pts = np.asarray(corners)[:, [a, b]]
                hull = pts[_hull(pts)]
                ax.add_patch(Polygon(hull, closed=True, fc="0.85", ec="0.5", lw=0.6,
                                     label=None))  # fmt: skip
                ax.text(*hull.mean(axis=0), box.name, fontsize=6, ha="center", color="0.35")
            for h in hand_samples:
                ax.plot(h[:, a], h[:, b], color="tab:blue", alpha=0.35, lw=0.8)
            ax.plot(hand_path[:, a], hand_path[:, b], "o--", color="tab:red", ms=4,
                    label="graph path (hand)")  # fmt: skip
            ax.plot(chosen[:, a], chosen[:, b], color="tab:purple", lw=2,
                    label="chosen (with LQR)")  # fmt: skip
            if demo is not None:
                hd = _hand(ts.arm, demo)
                ax.plot(
                    hd[:, a], hd[:, b], color="tab:green", lw=1.6, label="withheld demonstration"
                )
            ax.plot([], [], color="tab:blue", alpha=0.35, lw=0.8, label="LQR samples (hand)")
            for point, word in ((hand_path[0], "start"), (hand_path[-1], "goal")):
                ax.annotate(word, (point[a], point[b]), xytext=(4, 4), textcoords="offset points",
                            fontsize=8, weight="bold")  # fmt: skip
            ax.set_xlabel("xyz"[a] + " (m)")
            ax.set_ylabel("xyz"[b] + " (m)")
            ax.set_title(f"end-effector, {name}", fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
            if col == 0:
                ax.legend(fontsize=7)
        fig.suptitle(f"{TASK_NAMES.get(task['task'], task['task'])}: {len(samples)} LQR samples "
                     "around the least-cost graph path, first withheld scene of trial 0")  # fmt: skip
        fig.tight_layout()
        p = out_dir / f"lqr_samples_{task['task']}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)

    fig, axes = plt.subplots(1, len(SETS), figsize=(5.5 * len(SETS), 3.8), squeeze=False)
    for ax, kind in zip(axes[0], SETS, strict=True):
        x = np.arange(len(result.tasks))
        for off, m, label, colour in ((-0.2, methods[4], "with LQR", "tab:blue"),
                                      (0.2, methods[2], "without LQR", "tab:orange")):  # fmt: skip
            stats = [mean_se(_per_trial(t, kind, m, "success_pct")) for t in result.tasks]
            mean = [s[0] for s in stats]
            err = [0.0 if not math.isfinite(s[1]) else s[1] for s in stats]
            ax.bar(x + off, mean, width=0.38, yerr=err, color=colour, capsize=3,
                   label=f"ours, {label}")  # fmt: skip
        for i, t in enumerate(result.tasks):
            p = PAPER_TABLE1.get(t["task"], {}).get(kind)
            if p is not None:
                ax.plot(i - 0.2, p[2], "k_", ms=18, mew=2.5,
                        label="paper, with LQR" if i == 0 else None)  # fmt: skip
            ab = PAPER_ABLATION.get(t["task"]) if kind == "test" else None
            if ab:
                ax.plot(i + 0.2, ab["without LQR"], "_", color="0.4", ms=18, mew=2.5,
                        label="paper, without LQR")  # fmt: skip
        ax.set_xticks(x)
        ax.set_xticklabels([TASK_NAMES.get(t["task"], t["task"]) for t in result.tasks])
        ax.set_xlim(-0.7, len(result.tasks) - 0.3)
        ax.set_ylim(0, 125)
        ax.set_ylabel("overall success (%)")
        ax.set_title(f"{SETS[kind]} scenes: mean ± s.e. over {result.config.n_trials} trials",
                     fontsize=9)  # fmt: skip
        ax.legend(fontsize=7, loc="upper center", ncol=2)
    fig.tight_layout()
    p = out_dir / "table1.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def _hull(pts: np.ndarray) -> np.ndarray:
    """Indices of the convex hull of 2-D points, counter-clockwise (monotone chain)."""
    order = np.lexsort((pts[:, 1], pts[:, 0]))

    def cross(o: int, a: int, b: int) -> float:
        return float((pts[a, 0] - pts[o, 0]) * (pts[b, 1] - pts[o, 1])
                     - (pts[a, 1] - pts[o, 1]) * (pts[b, 0] - pts[o, 0]))  # fmt: skip

    lower: list[int] = []
    for i in order:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], i) <= 0:
            lower.pop()
        lower.append(int(i))
    upper: list[int] = []
    for i in order[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], i) <= 0:
            upper.pop()
        upper.append(int(i))
    return np.array(lower[:-1] + upper[:-1])
