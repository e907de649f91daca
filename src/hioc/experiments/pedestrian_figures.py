"""Figures of the pedestrian experiment: Fig. 4 (validation NLL per iteration, all trajectories),
sampled against real walks, and the prediction measures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["draw_all", "draw_layout"]

COLOURS = {"Gibbs": "tab:blue", "IOHC": "tab:orange", "constant velocity": "tab:gray"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_layout(ax: Any, layout: Any, *, goals: bool = True) -> None:
    """Outline, objects (grey), doors (green squares) and seats (purple triangles) on ``ax``."""
    from matplotlib.patches import Polygon as Patch

    x, y = layout.outline.exterior.xy
    ax.plot(x, y, color="black", lw=1.5)
    for i, obj in enumerate(layout.objects.values()):
        for part in getattr(obj, "geoms", [obj]):
            ax.add_patch(
                Patch(
                    np.column_stack(part.exterior.xy),
                    closed=True,
                    fc="0.6",
                    ec="0.3",
                    label="desk, cabinet or wall" if i == 0 else None,
                )
            )
    if goals:
        d = np.array(list(layout.doors.values()))
        ax.scatter(d[:, 0], d[:, 1], marker="s", s=40, c="tab:green", zorder=5, label="door")
        if layout.desks:
            s = np.array(list(layout.desks.values()))
            ax.scatter(s[:, 0], s[:, 1], marker="^", s=40, c="tab:purple", zorder=5, label="seat")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _curves(ax: Any, runs: list[dict[str, Any]], title: str) -> None:
    for k, r in enumerate(runs):
        for name in ("Gibbs", "IOHC"):
            val = r["curves"][name]["val"]
            ax.plot(
                np.arange(len(val)),
                val,
                color=COLOURS[name],
                lw=2.0 if k == 0 else 0.8,
                alpha=1.0 if k == 0 else 0.5,
                label=f"{name} (seed {r['seed']})" if k == 0 else None,
            )
    stages = runs[0]["curves"]["IOHC"]["stage"]
    for i in range(1, len(stages)):
        if stages[i] != stages[i - 1]:
            ax.axvline(i, color=COLOURS["IOHC"], ls=":", lw=1)
            ax.text(i, ax.get_ylim()[1], f" IOHC {stages[i]}", va="top", fontsize=8)
    ax.plot([], [], color=COLOURS["IOHC"], ls=":", lw=1, label="IOHC stage starts (thick seed)")
    ax.plot([], [], color="0.5", lw=0.8, label="other seeds (thin)")
    ax.set_xlabel("training iteration (records of every stage, in order)")
    ax.set_ylabel("validation NLL (mean per trajectory)")
    ax.set_title(title)
    ax.legend(fontsize=8)


def draw_all(result: Any, out_dir: Path) -> list[Path]:
    """Write the three figures into ``out_dir``; return their paths."""
    plt = _plt()
    c = result.config
    layout = result.world.layout
    paths = []

    n_panels = 3 if result.large else 2
    fig, axes = plt.subplots(1, n_panels, figsize=(6.2 * n_panels, 5.2))
    _curves(axes[0], result.main, f"Fig. 4: {c.n_train} training / {c.n_val} validation walkers")
    if result.large:
        _curves(
            axes[1],
            result.large,
            f"larger split: {c.large_train} training / {c.large_val} validation",
        )
    ax = axes[-1]
    draw_layout(ax, layout)
    for i, xy in enumerate(result.main[0]["tracks"]):
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color="tab:red",
            lw=0.7,
            alpha=0.6,
            label="simulated walker track" if i == 0 else None,
        )
    ax.set_title(
        f"all {len(result.main[0]['tracks'])} walkers of seed {result.main[0]['seed']}, overhead"
    )
    ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("Pedestrian prediction (paper 000, Sec. 5.3): Gibbs vs IOHC on JuPedSim walkers")
    fig.tight_layout()
    paths.append(out_dir / "fig4_validation_nll.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    examples = result.main[0]["prediction"]["examples"]
    fig, axes = plt.subplots(2, len(examples), figsize=(4.2 * len(examples), 7.2), squeeze=False)
    for j, ex in enumerate(examples):
        for i, name in enumerate(("Gibbs", "IOHC")):
            ax = axes[i, j]
            draw_layout(ax, layout, goals=False)
            for k, pts in enumerate(ex[name]):
                ax.plot(
                    pts[:, 0],
                    pts[:, 1],
                    color=COLOURS[name],
                    lw=0.8,
                    alpha=0.6,
                    label=f"{name} samples" if k == 0 else None,
                )
            real = ex["real"]
            ax.plot(real[:, 0], real[:, 1], color="black", lw=2, label="real walker")
            ax.scatter(*real[0], marker="o", c="tab:green", s=50, zorder=6, label="start")
            ax.scatter(*real[-1], marker="*", c="tab:red", s=90, zorder=6, label="goal")
            ax.set_title(f"{name}: held-out walker {j + 1}", fontsize=10)
            if j == 0:
                ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(
        f"Sampled walks ({c.n_samples} per model) vs the real held-out walker, "
        f"seed {result.main[0]['seed']}"
    )
    fig.tight_layout()
    paths.append(out_dir / "sampled_vs_real.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    pred = result.summary["prediction"]
    first = result.main[0]["prediction"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    ax = axes[0]
    bins = np.arange(5)
    ax.bar(
        bins - 0.27, first["real_angle_histogram"], 0.27, color="black", label="real (projected)"
    )
    for k, name in enumerate(("Gibbs", "IOHC")):
        ax.bar(
            bins + 0.27 * k,
            first[name]["angle_histogram"],
            0.27,
            color=COLOURS[name],
            label=f"{name} samples",
        )
    ax.set_xticks(bins, ["0", "45", "90", "135", "180"])
    ax.set_xlabel("turning angle between successive steps (degrees)")
    ax.set_ylabel("fraction of steps")
    ax.set_title(f"turning-angle distribution, seed {result.main[0]['seed']}")
    ax.legend(fontsize=8)
    ax = axes[1]
    names = ("Gibbs", "IOHC", "constant velocity")
    for k, name in enumerate(names):
        for h, key in enumerate(("err2", "err5")):
            ci = pred[name][key]
            mean = ci["mean"]
            err = None if not np.isfinite(ci["low"]) else [[mean - ci["low"]], [ci["high"] - mean]]
            ax.bar(
                h + 0.27 * (k - 1),
                mean,
                0.27,
                yerr=err,
                capsize=3,
                color=COLOURS[name],
                label=name if h == 0 else None,
            )
    ax.set_xticks([0, 1], ["after 2 s", "after 5 s"])
    ax.set_ylabel("final-position error (m)")
    ax.set_title(f"prediction from the first {c.observe:g} s of a track\n(mean over seeds, 95% CI)")
    ax.legend(fontsize=8)
    ax = axes[2]
    for k, name in enumerate(("Gibbs", "IOHC")):
        ci = pred[name]["mhd"]
        err = (
            None
            if not np.isfinite(ci["low"])
            else [[ci["mean"] - ci["low"]], [ci["high"] - ci["mean"]]]
        )
        ax.bar(k, ci["mean"], 0.6, yerr=err, capsize=4, color=COLOURS[name], label=name)
    ax.set_xticks([0, 1], ["Gibbs", "IOHC"])
    ax.set_ylabel("modified Hausdorff distance (m)")
    ax.set_title("sampled start-to-goal walk vs real track\n(mean over seeds, 95% CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "prediction.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths
