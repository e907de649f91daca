"""Figures of the nav2d experiment (paper 000, Fig. 2): examples, cost maps, NLL and surrogates.

Every panel says which seed, which step rule and which iterate it shows; compared cost maps share
one colour scale and one labelled colour bar; obstacles are drawn in one colour with a legend entry.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hioc.experiments.nav2d import Nav2DResult

__all__ = ["draw_all"]

COLOURS = {
    "direct": "#1f77b4",
    "perceptron": "#ff7f0e",
    "replacement": "#2ca02c",
    "soft_backup": "#d62728",
}
OBSTACLE = "#404040"
DEMO = "#f2f2f2"


def draw_all(result: Nav2DResult, out_dir: Path) -> list[Path]:
    """Write every figure into ``out_dir`` and return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    out_dir = Path(out_dir)
    return [
        _examples(result, out_dir / "fig2_examples.png"),
        _cost_maps(result, out_dir / "fig2_cost_maps.png"),
        _nll(result, "algorithm1", out_dir / "fig2_nll.png"),
        _surrogates(result, out_dir / "fig2_surrogates.png"),
        _nll(result, "adaptive", out_dir / "nll_adaptive_eg.png"),
        _seeds(result, out_dir / "fig2_seeds.png"),
    ]


def _grid(ax: Any, n: int) -> None:
    ax.set_xlim(-0.5, n - 0.5)
    ax.set_ylim(n - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _obstacles(ax: Any, blocked: np.ndarray) -> None:
    from matplotlib.colors import ListedColormap

    ax.imshow(np.where(blocked, 1.0, np.nan), cmap=ListedColormap([OBSTACLE]), vmin=0, vmax=1)


def _examples_and_ends(ax: Any, result: Nav2DResult, colour: str = DEMO) -> list[Any]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    w = result.world
    for p in w.examples:
        rc = w.graph.positions[p]
        ax.plot(rc[:, 1], rc[:, 0], "-", color=colour, lw=1.3, alpha=0.9)
    s, g = w.cell(w.start), w.cell(w.goal)
    ax.plot(s[1], s[0], "o", color="#00c000", mec="k", ms=9)
    ax.plot(g[1], g[0], "X", color="#ff2020", mec="k", ms=11)
    return [
        Line2D([], [], color=colour, lw=1.5, label=f"demonstration ({len(w.examples)})"),
        Line2D([], [], ls="", marker="o", color="#00c000", mec="k", ms=8, label="start"),
        Line2D([], [], ls="", marker="X", color="#ff2020", mec="k", ms=9, label="goal"),
        Patch(color=OBSTACLE, label="obstacle"),
    ]


def _examples(result: Nav2DResult, path: Path) -> Path:
    import matplotlib.pyplot as plt

    w = result.world
    fig, ax = plt.subplots(figsize=(5.0, 5.2))
    ax.imshow(np.ones(w.shape), cmap="gray", vmin=0, vmax=1)
    _obstacles(ax, w.blocked)
    handles = _examples_and_ends(ax, result, colour="#1f4fb0")
    ax.scatter(w.centres[:, 1], w.centres[:, 0], marker="+", color="#a0a0a0", s=40, zorder=3)
    from matplotlib.lines import Line2D

    handles.append(
        Line2D([], [], ls="", marker="+", color="#a0a0a0", ms=8, label="RBF feature centre")
    )
    ax.legend(handles=handles, loc="lower right", fontsize=8, framealpha=0.9)
    _grid(ax, w.shape[0])
    ax.set_title(
        f"Training examples (seed {result.config.seed}): {len(w.examples)} demonstrations,\n"
        "one start, one goal, routes on both sides of the obstacle",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cost_maps(result: Nav2DResult, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from hioc.experiments.nav2d import SHORT

    w, cfg = result.world, result.config
    runs = result.runs[0]["algorithm1"]
    q = result.summary["protocols"]["algorithm1"]["per_seed"][0]["methods"]
    direct, sb = runs["direct"], runs["soft_backup"]
    panels = [
        (
            direct["weights"],
            f"Learned by minimising the NLL directly\nfinal iterate ({direct['iterations']}), "
            f"NLL {q['direct']['nll_final']:.1f}",
        ),
        (
            sb["best_weights"],
            f"Learned by minimising the soft backup\nits lowest-NLL iterate ({sb['argmin']}), "
            f"NLL {q['soft_backup']['nll_min']:.1f}",
        ),
        (
            sb["weights"],
            f"Learned by minimising the soft backup\nfinal iterate ({sb['iterations']}), "
            f"NLL {q['soft_backup']['nll_final']:.1f}",
        ),
    ]
    maps = [w.cost_map(weights) for weights, _ in panels]
    lo = float(min(np.nanmin(m) for m in maps))
    hi = float(max(np.nanmax(m) for m in maps))
    fig, axes = plt.subplots(1, 3, figsize=(14, 5.3), constrained_layout=True)
    for ax, image, (_, title) in zip(axes, maps, panels, strict=True):
        im = ax.imshow(image, cmap="viridis", vmin=lo, vmax=hi)
        _obstacles(ax, w.blocked)
        handles = _examples_and_ends(ax, result)
        _grid(ax, w.shape[0])
        ax.set_title(title, fontsize=10)
    axes[0].legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.85)
    fig.colorbar(
        im, ax=axes, shrink=0.8, label="cost of entering a cell, w . f(cell) (one scale for all)"
    )
    fig.suptitle(
        f"Cost maps of Fig. 2 (centre panels), seed {cfg.seed}, Algorithm 1 with a fixed step "
        f"{cfg.fixed_step:g} (our reading); {SHORT['soft_backup']} shown at two iterates",
        fontsize=11,
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _stop_note(run: dict[str, Any], max_iter: int) -> str:
    if run["iterations"] >= max_iter:
        return ""
    from hioc.experiments.nav2d import stop_reason

    return f"\n(stopped at {run['iterations']}: {stop_reason(run['message'])})"


def _nll(result: Nav2DResult, proto: str, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from hioc.experiments.nav2d import METHODS, SHORT, protocol_title

    cfg = result.config
    runs = result.runs[0][proto]
    fig, ax = plt.subplots(figsize=(7.8, 5.0))
    for m in METHODS:
        r = runs[m]
        y = np.asarray(r["nll"])
        x = np.arange(y.size)
        label = f"minimising the {SHORT[m]}" + _stop_note(r, cfg.max_iter)
        ax.plot(x, y, color=COLOURS[m], lw=1.8, label=label)
        ax.plot(r["argmin"], y[r["argmin"]], "v", color=COLOURS[m], ms=7, mec="k")
        if r["iterations"] < cfg.max_iter:
            ax.plot(x[-1], y[-1], "s", color=COLOURS[m], ms=7, mec="k")
    ax.axhline(
        result.summary["uniform_policy_nll"][0], color="gray", ls=":", lw=1.2,
        label="uniform random policy",
    )  # fmt: skip
    from matplotlib.lines import Line2D

    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], ls="", marker="v", color="w", mec="k", label="lowest NLL"))
    if any(runs[m]["iterations"] < cfg.max_iter for m in METHODS):
        handles.append(
            Line2D([], [], ls="", marker="s", color="w", mec="k", label="run stopped early")
        )
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlim(-0.5, cfg.max_iter * 1.1)
    ax.set_xlabel("iteration (linear up to 10, logarithmic beyond)")
    ax.set_ylabel("negative log-likelihood l (Eq. 3), summed over decisions")
    ax.set_title(
        f"NLL of each objective's iterates (Fig. 2, right), seed {cfg.seed}\n"
        + textwrap.fill(protocol_title(proto, cfg), 100),
        fontsize=9,
    )
    ax.legend(handles=handles, fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
    ax.grid(alpha=0.3)
    ax.margins(y=0.05)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _surrogates(result: Nav2DResult, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from hioc.experiments.nav2d import METHODS, SHORT

    cfg = result.config
    runs = result.runs[0]["algorithm1"]
    names = {
        "direct": "NLL l",
        "perceptron": "perceptron h",
        "soft_backup": "soft backup l~",
        "replacement": "replacement",
    }
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), sharex=True)
    for ax, m in zip(axes.ravel(), METHODS, strict=True):
        b = runs[m]["bounds"]
        x = np.asarray(b["iteration"])
        for k in ("replacement", "direct", "soft_backup", "perceptron"):
            ax.plot(
                x, b[k], color=COLOURS[k], lw=2.2 if k == m else 1.3,
                ls="-" if k in (m, "direct") else "--", label=names[k],
            )  # fmt: skip
        ax.set_yscale("log")
        ax.set_xscale("symlog", linthresh=10)
        ax.set_title(f"at the iterates of minimising the {SHORT[m]}", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.set_ylabel("value (log scale)")
    for ax in axes[1]:
        ax.set_xlabel("iteration (linear up to 10, logarithmic beyond)")
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(
        "How the surrogates bound the NLL (we find h <= l~ <= l <= replacement at every iterate)"
        f"\nseed {cfg.seed}, Algorithm 1 with a fixed step {cfg.fixed_step:g} (our reading); "
        "the minimised objective drawn thick",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _seeds(result: Nav2DResult, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from hioc.experiments.nav2d import METHODS, PROTOCOLS, SHORT

    cfg = result.config
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    titles = {
        "algorithm1": f"Algorithm 1, fixed step {cfg.fixed_step:g} (our reading)",
        "adaptive": "hioc's adaptive exponentiated gradient",
    }
    for ax, proto in zip(axes, PROTOCOLS, strict=True):
        per_seed = result.summary["protocols"][proto]["per_seed"]
        for j, m in enumerate(METHODS):
            y = [s["methods"][m]["nll_min"] for s in per_seed]
            ax.plot(
                np.asarray(cfg.seeds) + 0.06 * (j - 1.5), y, "o-", color=COLOURS[m],
                label=f"minimising the {SHORT[m]}", ms=6, lw=1,
            )  # fmt: skip
        verdict = result.summary["protocols"][proto]["verdicts"][0]["outcome"]
        ax.set_title(f"{titles[proto]}\n'soft backup performs best': {verdict}", fontsize=9)
        ax.set_xticks(cfg.seeds)
        ax.set_xlabel("seed (each draws its own world)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("lowest NLL reached (Eq. 3)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Lowest NLL of each objective's iterates, per seed", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
