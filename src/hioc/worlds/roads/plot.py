"""Pictures of road networks: a turn decision, its options and every model's predicted distribution."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hioc.decisions import DecisionArrays
from hioc.worlds.roads.network import RoadNetwork
from hioc.worlds.roads.tags import TURN_TYPES

__all__ = ["plot_turn_prediction", "turn_figure_inputs"]


def plot_turn_prediction(
    net: RoadNetwork,
    path: str | Path,
    *,
    trips: Sequence[np.ndarray],
    prefix: np.ndarray,
    goal: int,
    state: int,
    candidates: np.ndarray,
    turns: Sequence[str],
    chosen: int,
    probs: dict[str, np.ndarray],
) -> Path:
    """Draw one turn decision in three panels and save it as PNG.

    Left: the network with some training trips, the test trip so far and its destination; centre:
    the intersection, zoomed, with its options (arrows, numbered, the taken one marked); right:
    every model's predicted probability of every option.

    Parameters
    ----------
    net : RoadNetwork
    path : str or Path
        Where to write the PNG.
    trips : list of array of int
        Segment paths of the training trips to draw.
    prefix : array of int
        The test trip's segments up to the decision (its last one is ``state``).
    goal : int
        The trip's destination segment.
    state : int
        The segment the driver is on.
    candidates : array of int, shape (k,)
        The next segments on offer.
    turns : list of str, length k
        Their turn types.
    chosen : int
        Index (into ``candidates``) of the one taken.
    probs : dict of str to array of float, shape (k,)
        Every model's probabilities of the options.

    Returns
    -------
    Path of the PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    path = Path(path)
    lines = [net.segment_polyline(s) for s in range(net.n_segments)]
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.8), gridspec_kw={"width_ratios": [1.2, 1, 1.1]})
    colors = plt.cm.tab10(np.arange(10))
    cand_colors = plt.cm.Set1(np.arange(9))
    labels = [
        f"{j + 1}: {kind}" + (" (taken)" if j == chosen else "") for j, kind in enumerate(turns)
    ]

    def draw_base(ax):
        ax.add_collection(LineCollection(lines, colors="0.8", linewidths=0.8))
        ax.set_aspect("equal")

    def draw_path(ax, segs, color, lw, **kw):
        pts = np.concatenate([net.segment_polyline(int(s)) for s in segs])
        ax.plot(pts[:, 0], pts[:, 1], color=color, lw=lw, **kw)

    ax = axes[0]
    draw_base(ax)
    for k, segs in enumerate(trips):
        draw_path(ax, segs, colors[k % 10], 1.6, alpha=0.85)
    draw_path(ax, prefix, "black", 2.5, label="test trip so far")
    goal_xy = net.graph.positions[goal]
    ax.plot(*goal_xy, "*", color="gold", mec="k", ms=16, label="its destination", zorder=5)
    jxy = net.junction_xy[net.end[state]]
    ax.plot(*jxy, "o", mfc="none", mec="red", ms=14, mew=2, label="decision shown", zorder=5)
    ax.autoscale()
    ax.set_title(f"{net.name}: {len(trips)} training trips, one test trip")
    ax.legend(loc="best", fontsize=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")

    ax = axes[1]
    draw_base(ax)
    draw_path(ax, prefix[-3:], "black", 1.5, label="arriving", ls="--", zorder=4)
    for j, s in enumerate(candidates):
        pl = net.segment_polyline(int(s))
        ax.plot(pl[:, 0], pl[:, 1], color=cand_colors[j], lw=4)
        ax.annotate(
            "",
            xy=pl[-1],
            xytext=pl[-2],
            arrowprops={"arrowstyle": "-|>", "color": cand_colors[j], "lw": 2},
        )
        ax.annotate(
            labels[j],
            pl[-1],
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=9,
            color=cand_colors[j],
            weight="bold",
        )
    seen = [net.segment_polyline(int(s)) for s in [*candidates, *prefix[-1:]]]
    r = float(np.clip(1.2 * max(np.abs(p - jxy).max() for p in seen), 40.0, 250.0))
    ax.set_xlim(jxy[0] - r, jxy[0] + r)
    ax.set_ylim(jxy[1] - r, jxy[1] + r)
    ax.set_title("the intersection and its options")
    ax.legend(loc="lower left", fontsize=8)

    ax = axes[2]
    models = list(probs)
    n_opt = len(candidates)
    width = 0.8 / n_opt
    x = np.arange(len(models))
    for j in range(n_opt):
        vals = [probs[m][j] for m in models]
        ax.bar(
            x + (j - (n_opt - 1) / 2) * width,
            vals,
            width,
            color=cand_colors[j],
            label=labels[j],
            edgecolor="k" if j == chosen else "none",
        )
    ax.set_xticks(x, [m.replace(" (Full)", "\n(Full)") for m in models], fontsize=9)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("predicted probability of the next segment")
    ax.set_title("predicted turn distributions")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def turn_figure_inputs(
    net: RoadNetwork,
    steps: DecisionArrays,
    trips: Sequence[Any],
    shown_trips: Sequence[Any],
    probs: dict[str, np.ndarray],
    *,
    compare: tuple[str, str] = ("IOHC (Full)", "Gibbs (Full)"),
    models: Sequence[str] = ("Markov model", "MaxEnt IOC (Full)", "Gibbs (Full)", "IOHC (Full)",
                             "Oracle"),
) -> dict[str, Any]:  # fmt: skip
    """The keyword arguments of :func:`plot_turn_prediction` for the most disputed decision.

    The decision of ``steps`` where the two ``compare`` models' distributions differ most (total
    variation), among those with three or more options, none shorter than 25 m, and no U-turn
    taken (so the picture shows an ordinary turn).

    Parameters
    ----------
    net : RoadNetwork
    steps : DecisionArrays
        The scored decisions (``steps.trajectory`` indexes ``trips``).
    trips : list of Trip
        The trips of ``steps``.
    shown_trips : list of Trip
        Other trips to draw on the map (some training trips).
    probs : dict of str to array of float, shape (K,)
        Every model's probability of every candidate of ``steps`` (flat, as ``steps.edges``).
    compare : (str, str)
        The two models whose disagreement picks the decision.
    models : list of str
        The models whose distributions are drawn (those present in ``probs``).
    """
    a, b = probs.get(compare[0]), probs.get(compare[1])
    best, best_tv = 0, -1.0
    heads = net.graph.heads
    for i in range(steps.n_decisions):
        lo, hi = steps.offsets[i], steps.offsets[i + 1]
        if hi - lo < 3 or a is None or b is None:
            continue
        cands = heads[steps.edges[lo:hi]]
        if net.length_m[cands].min() < 25.0:
            continue  # too short to see on the zoomed map
        if cands[steps.chosen[i]] == net.reverse[steps.node[i]]:
            continue  # show an ordinary turn, not a U-turn
        tv = 0.5 * np.abs(a[lo:hi] - b[lo:hi]).sum()
        if tv > best_tv:
            best, best_tv = i, tv
    lo, hi = steps.offsets[best], steps.offsets[best + 1]
    trip = trips[int(steps.trajectory[best])].segments
    state = int(steps.node[best])
    upto = int(np.flatnonzero(trip == state)[0])
    return {
        "net": net,
        "trips": [t.segments for t in shown_trips],
        "prefix": trip[: upto + 1],
        "goal": int(trip[-1]),
        "state": state,
        "candidates": net.graph.heads[steps.edges[lo:hi]],
        "turns": [TURN_TYPES[t] for t in net.turn[steps.edges[lo:hi]]],
        "chosen": int(steps.chosen[best]),
        "probs": {m: probs[m][lo:hi] / probs[m][lo:hi].sum() for m in models if m in probs},
    }
