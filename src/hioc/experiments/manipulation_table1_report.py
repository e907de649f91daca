"""Paper 002's Table 1 in the report of ``hioc reproduce manipulation``: tables, verdicts, figures.

Every cell is the mean ± standard error over the test scenes of one task (the two approach tasks
also pooled, as the paper's "L/R Approach" column), computed from the per-scene values the
:class:`~hioc.experiments.manipulation_table1.Table1Collector` kept; the paper's number stands
beside it. The ordering claims are decided by :func:`hioc.verdicts.best_of`, the test scenes
playing the part of seeds (paired: every method ran on the same scenes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hioc.experiments.manipulation_table1 import HUMAN, METHODS
from hioc.runs.protocol import markdown_table
from hioc.verdicts import Verdict, best_of, mean_se, plus_minus

__all__ = ["PAPER", "blocks", "figures", "markdown", "rows"]

#: Columns of Table 1: (heading, metric field).
COLUMNS = {
    "approach": (("In Coll. (%)", "in_collision_pct"), ("Wrong side (%)", "wrong_side_pct")),
    "move_can": (("In Coll. (%)", "in_collision_pct"), ("Norm. Dev. (deg)", "normal_deviation_deg")),
    "laptop": (("In Coll. (%)", "in_collision_pct"), ("Norm. Dev. (deg)", "normal_deviation_deg"),
               ("Above laptop (%)", "above_electronics_pct")),
}  # fmt: skip

#: Paper 002, Table 1, cell by cell (the paper gives no error bar on "In Coll.").
PAPER = {
    "approach": {HUMAN: ("0.5", "33 ± 2.1"), METHODS[1]: ("0.4", "57 ± 2.9"),
                 METHODS[2]: ("5.1", "45 ± 2.9"), METHODS[3]: ("1.4", "27 ± 1.9"),
                 METHODS[4]: ("2.4", "29 ± 2.2"), METHODS[5]: ("1.2", "25 ± 1.6")},
    "move_can": {HUMAN: ("1.9", "9.4 ± 0.6"), METHODS[1]: ("0.1", "13.0 ± 0.8"),
                 METHODS[2]: ("8.9", "10.8 ± 0.6"), METHODS[3]: ("4.7", "8.9 ± 0.2"),
                 METHODS[4]: ("1.9", "8.8 ± 0.2"), METHODS[5]: ("0.5", "8.6 ± 0.2")},
    "laptop": {HUMAN: ("2.7", "7.4 ± 0.5", "2.1 ± 0.9"), METHODS[1]: ("12.9", "18.2 ± 1.7", "17.3 ± 3.3"),
               METHODS[2]: ("12.8", "9.9 ± 0.5", "11.1 ± 2.3"), METHODS[3]: ("4.5", "5.5 ± 0.4", "3.1 ± 1.0"),
               METHODS[4]: ("6.1", "5.4 ± 0.4", "4.3 ± 1.5"), METHODS[5]: ("4.0", "5.3 ± 0.4", "1.2 ± 0.5")},
}  # fmt: skip
ALL_FIELDS = ("in_collision_pct", "wrong_side_pct", "normal_deviation_deg", "above_electronics_pct",
              "success")  # fmt: skip


def _kind(task: str) -> str:
    return "approach" if task.startswith("approach") else task


def blocks(result: Any) -> list[dict[str, Any]]:
    """Table 1 blocks: one per task, plus the two approach tasks pooled (when both ran).

    Each: ``name``, ``kind`` (the paper's column group) and ``per_scene`` (method -> metric ->
    values over the test scenes).
    """
    out = []
    for t in result.tasks:
        out.append(
            {"name": t["task"], "kind": _kind(t["task"]), "per_scene": t["table1"]["per_scene"]}
        )
    appr = [b for b in out if b["kind"] == "approach"]
    if len(appr) > 1:
        pooled = {m: {f: [x for b in appr for x in b["per_scene"][m][f]] for f in ALL_FIELDS}
                  for m in METHODS}  # fmt: skip
        out.append({"name": "approach (L/R pooled)", "kind": "approach", "per_scene": pooled})
    return out


def _pm(values: list[float]) -> str:
    return plus_minus(*mean_se(values, finite_only=True), 1)


def rows(result: Any) -> list[dict[str, Any]]:
    """JSON rows: one per block and method, with ``method``, ``task`` and every metric (± s.e.)."""
    out = []
    for b in blocks(result):
        for m in METHODS:
            vals = b["per_scene"][m]
            row: dict[str, Any] = {"task": b["name"], "method": m, "n": len(vals["success"])}
            for f in ALL_FIELDS:
                mean, se = mean_se(vals[f], finite_only=True)
                key = "success_pct" if f == "success" else f
                row[key] = 100.0 * mean if f == "success" else mean
                row[f"{key}_se"] = 100.0 * se if f == "success" else se
            row["paper"] = dict(zip([c for c, _ in COLUMNS[b["kind"]]], PAPER[b["kind"]][m],
                                    strict=True))  # fmt: skip
            out.append(row)
    return out


def verdicts(block: dict[str, Any]) -> list[Verdict]:
    """The paper's ordering claims on one block's task metrics (module docstring)."""
    out = []
    algos = [m for m in METHODS if m != HUMAN]
    for heading, field in COLUMNS[block["kind"]][1:]:
        scores = {m: block["per_scene"][m][field] for m in algos}
        if any(not np.all(np.isfinite(v)) for v in scores.values()):
            continue
        best = best_of(scores)
        out.append(Verdict(f"LTO + sampled is best on {heading}", best.outcome_for(METHODS[5]),
                           best.rule, f"{best.summary()}; means " + ", ".join(
                               f"{k} {v:.2f}" for k, v in best.means.items())))  # fmt: skip
        worst = best_of(scores, lower_is_better=False)
        out.append(Verdict(f"CHOMP is worst on {heading}", worst.outcome_for(METHODS[1]),
                           worst.rule + " (higher = worse)",
                           "worst: " + worst.summary().replace(" is best", " is worst")))  # fmt: skip
        human = best_of({METHODS[5]: scores[METHODS[5]], HUMAN: block["per_scene"][HUMAN][field]})
        out.append(Verdict(f"LTO + sampled beats the human on {heading}",
                           human.outcome_for(METHODS[5]), human.rule, human.summary()))  # fmt: skip
    return out


def markdown(result: Any) -> list[str]:
    """The Table 1 section and the locally-optimal IOC section, as lines."""
    c = result.config
    lines = [
        "## Table 1 of paper 002: CHOMP, graph paths and LTO on the test scenes",
        "",
        f"Every method on every test scene; CHOMP and LTO optimise {c.n_waypoints} free waypoints "
        f"(start and goal fixed). CHOMP: step 0.005, 0.1 m threshold, unit weights, "
        f"{c.chomp_iter} iterations, from the straight line and {c.n_random - 1} random smooth "
        f"perturbations (executed: lowest CHOMP objective). LTO: {c.lto_iter} iterations, eta = "
        "10, 1/lambda = 0.01 on the carry tasks and eta = 4, 1/lambda = 0.025 on the approach "
        "tasks, from the same random starts (LTO + random), the least-cost graph path, or the "
        f"{c.n_samples} sampled graph paths interpolated 10x (executed: lowest learned cost). "
        "Ours: mean ± standard error over the test scenes; paper: real PR2/WAM demonstrations "
        "(other scenes, other users).",
        "",
    ]
    for b in blocks(result):
        cols = COLUMNS[b["kind"]]
        head = ["method"] + [x for h, _ in cols for x in (h, "paper")] + ["success (%)"]
        body = []
        for m in METHODS:
            vals = b["per_scene"][m]
            cells = [x for (_, f), p in zip(cols, PAPER[b["kind"]][m], strict=True)
                     for x in (_pm(vals[f]), p)]  # fmt: skip
            body.append([m, *cells, f"{100 * float(np.mean(vals['success'])):.0f}"])
        n = len(b["per_scene"][HUMAN]["success"])
        lines += [f"### {b['name']} ({n} test scenes)", "", markdown_table(head, body), ""]
        vs = verdicts(b)
        if vs:
            lines += [markdown_table(["claim", "outcome", "evidence"],
                                     [[v.claim, v.outcome, v.evidence] for v in vs]), "",
                      f"Rule: {vs[0].rule}.", ""]  # fmt: skip
    secs = {}
    for t in result.tasks:
        for k, v in t["table1"]["seconds"].items():
            secs[k] = secs.get(k, 0.0) + v
    n_test = sum(t["n_test"] for t in result.tasks)
    lines += ["Seconds per test scene (mean over all tasks): " + ", ".join(
        f"{k} {v / max(n_test, 1):.1f}" for k, v in secs.items()) + ".", ""]  # fmt: skip
    lines += _local_ioc_lines(result)
    return lines


def _local_ioc_lines(result: Any) -> list[str]:
    runs = [t["local_ioc"] for t in result.tasks if t.get("local_ioc")]
    if not runs:
        return []
    lines = [
        "## Locally-optimal IOC (paper 002, Sec. 4.3)",
        "",
        "theta learned without the graph, by matching the mean features of LTO outputs to the "
        "demonstrations' (projected subgradient, step 1/sqrt(k + 1), l2 = 0.1; "
        "`hioc.trajopt.local_ioc`). Gap = L1 norm of the mean feature difference, 0 when the "
        "learned cost reproduces the demonstrations' feature statistics. Test: LTO + random on the "
        "test scenes with the learned weights, beside the graph-learned weights from the same "
        "starts. Loss curves: local_ioc.png.",
        "",
    ]
    for r in runs:
        cols = COLUMNS[_kind(r["task"])][1:]  # the task metrics (collisions shown alone)
        g = r["graph"]["test_per_scene"]
        body = [["graph-learned weights (MaxEnt on the graph)", "-", "-", "-", "-",
                 _pm(g["in_collision_pct"]), *(_pm(g[f]) for _, f in cols), "-"]]  # fmt: skip
        for v in r["versions"]:
            ps = v["test_per_scene"]
            verdicts = "; ".join(
                f"{h}: " + best_of({"graph": g[f], "local": ps[f]}).summary() for h, f in cols
            )
            final_step = [x for x in v["history"]["step"] if np.isfinite(x)][-1:] or [float("nan")]
            body.append([v["name"], f"{v['n_iter']}", "yes" if v["converged"] else "no",
                         v["gap_curve"], f"{final_step[0]:.3g}", _pm(ps["in_collision_pct"]),
                         *(_pm(ps[f]) for _, f in cols), verdicts])  # fmt: skip
        lines += [f"### {r['task']} ({r['n_train_scenes']} training scenes)", "", markdown_table(
            ["version", "iterations", "converged", "feature gap", "last weight step",
             "test in coll. (%)", *(f"test {h}" for h, _ in cols), "graph vs local (paired)"],
            body), ""]  # fmt: skip
    return lines


def _faces(corners: np.ndarray) -> list[np.ndarray]:
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [corners[list(f)] for f in idx]


COLOURS = {HUMAN: "#000000", METHODS[1]: "#d62728", METHODS[2]: "#8c564b",
           METHODS[3]: "#1f77b4", METHODS[4]: "#ff7f0e", METHODS[5]: "#2ca02c"}  # fmt: skip
FILL = {"table": "#c8b79a", "target": "#e0a030", "electronic": "#3b6fb6", "object": "#9a9a9a"}


def figures(result: Any, out_dir: Path) -> list[Path]:
    """``paths_<task>.png`` (3-D and top view of a test scene, every method's hand path) and
    ``local_ioc.png`` (its loss and gap curves)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Polygon
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    paths = []
    for t in result.tasks:
        ex = t["table1"]["example"]
        if ex is None:
            continue
        fig = plt.figure(figsize=(15.5, 6.2))
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        top = fig.add_subplot(1, 2, 2)
        # The view: every hand path and every object; the table is cut to it (it is axis-aligned,
        # so clipping its corners gives the visible part of the box).
        pts = np.concatenate([np.asarray(v) for v in ex["hand_paths"].values()]
                             + [np.asarray(b["corners"]) for b in ex["boxes"]
                                if b["kind"] != "table"])  # fmt: skip
        lo, hi = pts.min(axis=0) - 0.05, pts.max(axis=0) + 0.05
        for b in ex["boxes"]:
            corners = np.asarray(b["corners"])
            if b["kind"] == "table":
                corners = np.clip(corners, [lo[0], lo[1], -np.inf], [hi[0], hi[1], np.inf])
            alpha = 0.2 if b["kind"] == "table" else 0.6
            ax.add_collection3d(Poly3DCollection(_faces(corners), facecolor=FILL[b["kind"]],
                                                 edgecolor="k", lw=0.3, alpha=alpha))  # fmt: skip
            if b["kind"] != "table":
                top.add_patch(Polygon(corners[[0, 2, 6, 4], :2], closed=True, alpha=0.7,
                                      facecolor=FILL[b["kind"]], edgecolor="k"))  # fmt: skip
                top.annotate(b["name"], corners[:, :2].mean(axis=0), ha="center", fontsize=7)
        # Widest line first, narrowest last: paths that coincide (CHOMP and LTO from the same
        # straight line, say) stay visible as nested bands.
        for j, name in enumerate(METHODS):
            h = np.asarray(ex["hand_paths"][name])
            style = "--" if name == HUMAN else "-"
            lw = 1.6 if name == HUMAN else 4.2 - 0.6 * j
            ax.plot(*h.T, style, color=COLOURS[name], lw=lw, label=name)
            top.plot(*h[:, :2].T, style, color=COLOURS[name], lw=lw, label=name)
        h = np.asarray(ex["hand_paths"][HUMAN])
        for view, pts in ((ax, h), (top, h[:, :2])):
            view.plot(*pts[0], "o", color="#8a3f9a", mec="k", ms=8)
            view.plot(*pts[-1], "s", color="#2f8a2f", mec="k", ms=8)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(min(lo[2], 0.0), max(hi[2], 0.3))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(
            f"{t['task']}: hand paths of every method on the first test scene", fontsize=10
        )
        top.set_aspect("equal")
        top.set_xlabel("x (m)")
        top.set_ylabel("y (m)")
        top.set_title("seen from above (circle: start, square: goal)", fontsize=10)
        kinds = sorted({b["kind"] for b in ex["boxes"]} - {"table"})
        handles, labels = top.get_legend_handles_labels()
        handles += [Patch(color=FILL[k], alpha=0.7) for k in kinds]
        labels += [f"{k} box" for k in kinds]
        top.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
        fig.tight_layout()
        p = out_dir / f"paths_{t['task']}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    runs = [t["local_ioc"] for t in result.tasks if t.get("local_ioc")]
    if runs:
        fig, axes = plt.subplots(len(runs), 3, figsize=(16, 3.8 * len(runs)), squeeze=False)
        for (ax_l, ax_g, ax_s), r in zip(axes, runs, strict=True):
            for v in r["versions"]:
                h = v["history"]
                it = np.arange(len(h["loss"]))
                ax_l.plot(it, h["loss"], marker=".", label=v["name"])
                ax_g.plot(it, h["gap"], marker=".", label=v["name"])
                step = np.asarray(h["step"], dtype=float)
                ax_s.semilogy(it[np.isfinite(step)], step[np.isfinite(step)], marker=".",
                              label=v["name"])  # fmt: skip
            ax_l.set_title(f"{r['task']}: loss mean theta.(F_demo - F_LTO) + l2 term", fontsize=9)
            ax_g.set_title(f"{r['task']}: feature gap ||F_demo - F_LTO||_1", fontsize=9)
            ax_s.set_title(f"{r['task']}: weight change ||theta_(k+1) - theta_k||", fontsize=9)
            for a in (ax_l, ax_g, ax_s):
                a.set_xlabel("IOC iteration")
                a.legend(fontsize=7)
            ax_l.set_ylabel("loss")
            ax_g.set_ylabel("L1 gap")
            ax_s.set_ylabel("L2 norm of the step (log)")
        fig.tight_layout()
        p = out_dir / "local_ioc.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
