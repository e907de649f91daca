"""Paper 000, Sec. 5.1 and Fig. 2: Gibbs IOC on a 2-D navigation problem vs the convex surrogates.

A grid world with an obstacle in the middle, 10 demonstrations from one start to one goal that take
several distinct routes (around either side of the obstacle, with different waypoints), cost
features = 14 randomly placed radial basis functions plus a constant, no regularisation. We optimise
by exponentiated gradient from the same start ``w_c = 1``, twice: Algorithm 1 as printed (a fixed
step; the figures) and hioc's adaptive exponentiated gradient (backtracking, growing step):

* the NLL of Eq. 3 directly ("direct");
* the perceptron objective (Eq. 6);
* the expert-augmentation ("replacement") objective (Sec. 4.2);
* the soft-backup objective (Algorithm 2, Theorem 4.1),

and record the true NLL of every iterate (the right panel of Fig. 2), the cost maps learned directly
and by the soft backup (the centre panels) and the examples (the left panel).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hioc._progress import progress as progress_iter
from hioc.gibbs import (
    DecisionSet,
    expert_augmentation_loss,
    gibbs_nll,
    perceptron_loss,
    soft_backup_loss,
)
from hioc.graph import Demonstration, Graph
from hioc.optim import exponentiated_gradient
from hioc.planning import cost_to_go
from hioc.runs.protocol import RunResult, markdown_table
from hioc.worlds.grid2d import rbf_features

__all__ = ["Config", "Nav2DResult", "build_world", "run"]

METHODS = ("direct", "perceptron", "replacement", "soft_backup")
_OBJECTIVES = {
    "direct": gibbs_nll,
    "perceptron": perceptron_loss,
    "replacement": expert_augmentation_loss,
    "soft_backup": soft_backup_loss,
}
_PROTOCOLS = {
    "algorithm1": "Algorithm 1 as printed: fixed-step exponentiated gradient (the figures)",
    "adaptive": "hioc.optim.exponentiated_gradient: backtracking, growing step",
}
_LABELS = {
    "direct": "direct NLL (Eq. 3)",
    "perceptron": "perceptron (Eq. 6)",
    "replacement": "replacement / expert augmentation (Sec. 4.2)",
    "soft_backup": "soft backup (Algorithm 2)",
}


@dataclass(frozen=True)
class Config:
    """Settings of the Sec. 5.1 experiment (defaults reproduce the paper's setup)."""

    seed: int = 0
    size: int = 32
    n_rbf: int = 14
    rbf_width: float = 0.12
    n_examples: int = 10
    n_iter: int = 300
    fixed_step: float = 2e-4
    step: float = 0.05
    levels_off_tol: float = 0.01

    @classmethod
    def quick(cls) -> Config:
        """A small, fast variant for CI."""
        return cls(size=16, n_iter=25)


@dataclass
class World:
    """The grid world: graph, obstacle mask, cell features and the demonstrations."""

    graph: Graph
    blocked: np.ndarray  # (size, size) bool
    cell_features: np.ndarray  # (size, size, n_rbf + 1)
    centres: np.ndarray  # (n_rbf, 2) (row, col)
    start: int
    goal: int
    examples: list[np.ndarray]  # node paths


def build_world(config: Config) -> World:
    """Grid, obstacle, RBF features and the 10 stochastic demonstrations (seeded by ``config``)."""
    rng = np.random.default_rng(config.seed)
    n = int(config.size)
    blocked = np.zeros((n, n), dtype=bool)
    lo, hi = round(0.38 * n), round(0.62 * n)
    blocked[lo:hi, lo:hi] = True
    free = np.argwhere(~blocked)
    centres = free[rng.choice(free.shape[0], size=config.n_rbf, replace=False)].astype(float)
    centres += rng.uniform(-0.5, 0.5, centres.shape)
    cells = rbf_features((n, n), centres, config.rbf_width * n)
    graph = Graph.from_grid((n, n), cells, connectivity=8, blocked=blocked)
    start = (n - 3) * n + 2  # bottom left
    goal = 2 * n + (n - 3)  # top right
    # Waypoints: half the examples pass above-left of the obstacle, half below-right, at
    # different distances from it, so the demonstrations disagree (stochastic behaviour).
    unit = graph.edge_costs(np.r_[np.zeros(config.n_rbf), 1.0])
    examples = []
    band = max(lo - 2, 1)  # free rows/cols between the border and the obstacle
    for i in range(config.n_examples):
        dr, dc = (int(v) for v in rng.integers(0, band, size=2))
        if i % 2 == 0:  # above-left of the obstacle
            r, c = lo - 1 - dr, lo - 1 - dc
        else:  # below-right
            r, c = hi + dr, hi + dc
        r, c = int(np.clip(r, 1, n - 2)), int(np.clip(c, 1, n - 2))
        waypoint = r * n + c
        leg1 = cost_to_go(graph, unit, waypoint).path(start)
        leg2 = cost_to_go(graph, unit, goal).path(waypoint)
        path = np.concatenate([leg1, leg2[1:]])
        first = int(np.flatnonzero(path == goal)[0])
        examples.append(path[: first + 1])
    return World(graph, blocked, cells, centres, start, goal, examples)


def _optimise_and_track(
    data: DecisionSet, method: str, config: Config, progress: bool
) -> dict[str, Any]:
    """EG on one objective from w = 1; the objective and the true NLL of every accepted iterate."""
    objective = _OBJECTIVES[method]
    iterates: list[np.ndarray] = []  # every accepted iterate, the start included
    w0 = np.ones(data.n_weights)
    res = exponentiated_gradient(
        lambda w: objective(data, w),
        w0,
        step=config.step,
        max_iter=config.n_iter,
        tol=0.0,
        progress=progress,
        desc=f"nav2d {method}",
        callback=lambda w, _record: iterates.append(w),
    )
    nll = [gibbs_nll(data, w)[0] for w in iterates]
    return {
        "objective": [rec["loss"] for rec in res.history],
        "nll": nll,
        "weights": res.x,
        "message": res.message,
        "iterates": iterates,
    }


@dataclass
class Nav2DResult(RunResult):
    """Curves, weights and the paper-claim checks of Sec. 5.1."""

    config: Config
    world: World
    runs: dict[str, dict[str, Any]]
    summary: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "experiment": "nav2d",
            "paper": "000 (Ratliff et al. 2009, IOHC), Sec. 5.1, Fig. 2",
            "config": asdict(self.config),
            "world": {
                "size": self.config.size,
                "n_nodes": self.world.graph.n_nodes,
                "n_edges": self.world.graph.n_edges,
                "start": self.world.start,
                "goal": self.world.goal,
                "rbf_centres": self.world.centres,
                "examples": [p.tolist() for p in self.world.examples],
                "n_decisions": int(sum(p.size - 1 for p in self.world.examples)),
            },
            "runs": {
                proto: {
                    m: {
                        "nll": r["nll"],
                        "objective": r["objective"],
                        "weights": r["weights"],
                        "message": r["message"],
                    }
                    for m, r in runs.items()
                }
                for proto, runs in self.runs.items()
            },
            "summary": self.summary,
        }

    def _protocol_markdown(self, proto: str) -> list[str]:
        s = self.summary["protocols"][proto]
        rows = []
        for m in METHODS:
            q = s["methods"][m]
            rows.append(
                [
                    _LABELS[m],
                    q["nll_start"],
                    q["nll_min"],
                    q["argmin"],
                    q["nll_final"],
                    q["drift"],
                    "yes" if q["levels_off"] else "no",
                    q["weight_norm"],
                    q["nll_after_rescale"],
                ]
            )
        table = markdown_table(
            [
                "method",
                "NLL start",
                "min NLL",
                "at iter",
                "final NLL",
                "final - min",
                "levels off",
                "final norm of w",
                "NLL of best alpha * w_final",
            ],
            rows,
        )
        gaps = s["gaps_at_direct_optimum"]
        gap_table = markdown_table(
            ["surrogate", "value at w_direct", "gap to l"],
            [
                ["NLL l", gaps["nll"], 0.0],
                ["perceptron h", gaps["perceptron"], gaps["nll"] - gaps["perceptron"]],
                ["soft backup l~", gaps["soft_backup"], gaps["nll"] - gaps["soft_backup"]],
                ["replacement", gaps["replacement"], gaps["replacement"] - gaps["nll"]],
            ],
        )
        claims = markdown_table(
            ["paper's claim (Sec. 4.3, 5.1)", "ours", "holds?"],
            [[c["claim"], c["ours"], c["holds"]] for c in s["claims"]],
        )
        return [
            f"## {_PROTOCOLS[proto]}",
            table,
            "Tightness at this protocol's direct optimum (order found: h <= l~ <= l <= "
            "replacement):",
            gap_table,
            claims,
        ]

    def to_markdown(self) -> str:
        n_dec = sum(p.size - 1 for p in self.world.examples)
        c = self.config
        parts = [
            "# nav2d: paper 000 Sec. 5.1 / Fig. 2 (Gibbs IOC vs convex approximations)",
            f"{c.size}x{c.size} 8-connected grid with a central obstacle, "
            f"{len(self.world.examples)} demonstrations ({n_dec} decisions) from one start to one "
            f"goal along several routes, {c.n_rbf} random RBF features + a constant, no "
            f"regularisation, from w = 1, {c.n_iter} iterations on each objective. The NLL columns "
            "are the true Eq. 3 NLL (summed over decisions) of each objective's iterates; the "
            f"uniform policy has NLL {self.summary['uniform_policy_nll']:.4g}. Seed {c.seed}. "
            "Two protocols: Algorithm 1 as printed (fixed step, the figures) and hioc's adaptive "
            "exponentiated gradient (backtracking, step grown by 1.2 after each accepted step).",
        ]
        for proto in self.runs:
            parts += self._protocol_markdown(proto)
        parts.append(
            "The paper gives Fig. 2 as a plot only (no numbers); its claims are qualitative. "
            "'Levels off' means final - min <= "
            f"{100 * c.levels_off_tol:g}% of min."
        )
        return "\n\n".join(parts)

    def figures(self, out_dir: Path) -> list[Path]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out_dir = Path(out_dir)
        n = self.config.size
        blocked = self.world.blocked
        paths = []

        def cost_map(w: np.ndarray) -> np.ndarray:
            c = self.world.cell_features @ w
            return np.ma.array(c, mask=blocked)

        def draw_examples(ax: Any) -> None:
            for p in self.world.examples:
                rc = self.world.graph.positions[p]
                ax.plot(rc[:, 1], rc[:, 0], "-", lw=1.5, alpha=0.8)
            s = divmod(self.world.start, n)
            g = divmod(self.world.goal, n)
            ax.plot(s[1], s[0], "go", ms=8, label="start")
            ax.plot(g[1], g[0], "rX", ms=10, label="goal")

        def grid_axes(ax: Any, title: str) -> None:
            ax.set_xlim(-0.5, n - 0.5)
            ax.set_ylim(n - 0.5, -0.5)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(title, fontsize=10)

        panels = {
            "fig2_examples.png": "examples",
            "fig2_cost_direct.png": "direct",
            "fig2_cost_soft_backup.png": "soft_backup",
            "fig2_nll.png": "algorithm1",
            "nll_adaptive_eg.png": "adaptive",
        }
        primary = self.runs["algorithm1"]
        for name, what in panels.items():
            fig, ax = plt.subplots(
                figsize=(4.5, 4.2) if what in ("examples", "direct", "soft_backup") else (5.5, 4.2)
            )
            if what == "examples":
                ax.imshow(np.where(blocked, 0.0, 1.0), cmap="gray", vmin=0, vmax=1)
                draw_examples(ax)
                ax.legend(loc="lower right", fontsize=8)
                grid_axes(ax, "training examples")
            elif what in ("direct", "soft_backup"):
                im = ax.imshow(cost_map(primary[what]["weights"]), cmap="viridis")
                fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="cost per cell")
                draw_examples(ax)
                title = "cost learned: direct NLL" if what == "direct" else "cost: soft backup"
                grid_axes(ax, title)
            else:
                runs = self.runs[what]
                for m in METHODS:
                    ax.plot(runs[m]["nll"], label=_LABELS[m], lw=1.8)
                ax.axhline(
                    self.summary["uniform_policy_nll"],
                    color="gray",
                    ls=":",
                    lw=1,
                    label="uniform policy",
                )
                ax.set_xlabel("iteration")
                ax.set_ylabel("negative log-likelihood (Eq. 3)")
                ax.set_title(f"NLL of each objective's iterates: {what}", fontsize=10)
                ax.legend(fontsize=7)
                ax.grid(alpha=0.3)
            fig.tight_layout()
            path = out_dir / name
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
        return paths


def run(config: Config | None = None, *, progress: bool = True) -> Nav2DResult:
    """Run the Sec. 5.1 experiment under both protocols and check the paper's claims."""
    config = Config() if config is None else config
    world = build_world(config)
    data = DecisionSet([Demonstration(world.graph, p) for p in world.examples])
    runs = {
        "algorithm1": {m: _algorithm1(data, m, config, progress) for m in METHODS},
        "adaptive": {m: _optimise_and_track(data, m, config, progress) for m in METHODS},
    }
    summary = {
        "uniform_policy_nll": float(data.log_n_actions.sum()),
        "protocols": {p: _summarise(data, r, config) for p, r in runs.items()},
    }
    return Nav2DResult(config, world, runs, summary)


def _algorithm1(data: DecisionSet, method: str, config: Config, progress: bool) -> dict[str, Any]:
    """Algorithm 1 as printed: ``w <- w * exp(-alpha g)`` with a fixed step, from ``w = 1``."""
    objective = _OBJECTIVES[method]
    w = np.ones(data.n_weights)
    iterates, values = [], []
    for _ in progress_iter(range(config.n_iter + 1), desc=f"nav2d {method}", enabled=progress):
        loss, grad = objective(data, w)
        iterates.append(w.copy())
        values.append(loss)
        w = w * np.exp(-np.clip(config.fixed_step * grad, -50, 50))
    return {
        "objective": values,
        "nll": [gibbs_nll(data, v)[0] for v in iterates],
        "weights": iterates[-1],
        "message": f"{config.n_iter} fixed steps of size {config.fixed_step}",
        "iterates": iterates,
    }


def _summarise(
    data: DecisionSet, runs: dict[str, dict[str, Any]], config: Config
) -> dict[str, Any]:
    """Per-method curve statistics, tightness, bound order and the paper-claim checks."""
    summary: dict[str, Any] = {"methods": {}}
    for m, r in runs.items():
        nll = np.asarray(r["nll"])
        i = int(np.argmin(nll))
        drift = float(nll[-1] - nll[i])
        summary["methods"][m] = {
            "nll_start": float(nll[0]),
            "nll_min": float(nll[i]),
            "argmin": i,
            "nll_final": float(nll[-1]),
            "drift": drift,
            "relative_drift": drift / float(nll[i]),
            "levels_off": bool(drift <= config.levels_off_tol * float(nll[i])),
            "iterations": int(nll.size - 1),
        }
    w_star = runs["direct"]["weights"]
    gaps = {
        "nll": gibbs_nll(data, w_star)[0],
        "perceptron": perceptron_loss(data, w_star)[0],
        "soft_backup": soft_backup_loss(data, w_star)[0],
        "replacement": expert_augmentation_loss(data, w_star)[0],
    }
    summary["gaps_at_direct_optimum"] = gaps
    # Shape vs scale: the NLL after the best rescaling alpha * w of each method's final weights
    # (scaling w_c keeps every shortest path, so this separates the cost map's shape from its size).
    alphas = np.geomspace(1e-2, 1e3, 61)
    for m, r in runs.items():
        vals = [gibbs_nll(data, a * r["weights"])[0] for a in alphas]
        i = int(np.argmin(vals))
        summary["methods"][m]["best_rescale"] = float(alphas[i])
        summary["methods"][m]["nll_after_rescale"] = float(vals[i])
        summary["methods"][m]["weight_norm"] = float(np.linalg.norm(r["weights"]))
    # Bounds checked at every iterate of every run: h <= l~ <= l <= replacement.
    order_ok, paper_order_ok = True, True
    for r in runs.values():
        for w in r["iterates"]:
            h, l = perceptron_loss(data, w)[0], gibbs_nll(data, w)[0]
            lt, ea = soft_backup_loss(data, w)[0], expert_augmentation_loss(data, w)[0]
            order_ok &= h - 1e-9 <= lt <= l + 1e-9 <= ea + 2e-9
            paper_order_ok &= l <= lt + 1e-9
    summary["order_h_le_softbackup_le_nll_le_replacement"] = bool(order_ok)
    summary["paper_order_nll_le_softbackup"] = bool(paper_order_ok)
    q = summary["methods"]
    approx = ("perceptron", "replacement", "soft_backup")
    best_approx = min(approx, key=lambda m: q[m]["nll_min"])
    tight = {
        "perceptron": gaps["nll"] - gaps["perceptron"],
        "soft_backup": gaps["nll"] - gaps["soft_backup"],
        "replacement": gaps["replacement"] - gaps["nll"],
    }
    tightest = min(tight, key=tight.get)
    best_shape = min(approx, key=lambda m: q[m]["nll_after_rescale"])
    summary["best_approximation_by_min_nll"] = best_approx
    summary["best_approximation_after_rescale"] = best_shape
    summary["tightest_at_direct_optimum"] = tightest
    summary["claims"] = [
        {
            "claim": "the soft-backup approximation performs best of the approximations",
            "ours": f"lowest NLL reached: {best_approx} ({q[best_approx]['nll_min']:.4g}); "
            + ", ".join(f"{m} {q[m]['nll_min']:.4g}" for m in approx),
            "holds": "yes" if best_approx == "soft_backup" else "no",
        },
        {
            "claim": "(our addition) soft backup learns the best cost-map shape",
            "ours": f"NLL after the best rescaling of the final weights: {best_shape} "
            + "("
            + ", ".join(f"{m} {q[m]['nll_after_rescale']:.4g}" for m in approx)
            + ")",
            "holds": "yes" if best_shape == "soft_backup" else "no",
        },
        {
            "claim": "soft backup is the tightest approximation (Sec. 4.3)",
            "ours": f"smallest gap to l at the direct optimum: {tightest} "
            + "("
            + ", ".join(f"{m} {v:.4g}" for m, v in tight.items())
            + ")",
            "holds": "yes" if tightest == "soft_backup" else "no",
        },
        {
            "claim": "soft backup converges to a suboptimal solution",
            "ours": f"final NLL {q['soft_backup']['nll_final']:.4g} vs direct "
            f"{q['direct']['nll_final']:.4g}",
            "holds": "yes"
            if q["soft_backup"]["nll_final"] > q["direct"]["nll_final"] + 1e-6
            else "no",
        },
        {
            "claim": "soft backup's NLL levels off (no significant rise from its minimum)",
            "ours": f"final - min = {q['soft_backup']['drift']:.4g} "
            f"({100 * q['soft_backup']['relative_drift']:.2g}% of min)",
            "holds": "yes" if q["soft_backup"]["levels_off"] else "no",
        },
        {
            "claim": "(our addition) soft backup's NLL drifts the least of the approximations",
            "ours": "final - min: " + ", ".join(f"{m} {q[m]['drift']:.4g}" for m in approx),
            "holds": "yes" if min(approx, key=lambda m: q[m]["drift"]) == "soft_backup" else "no",
        },
        {
            "claim": "perceptron and replacement NLLs drift up from their minimum",
            "ours": ", ".join(
                f"{m}: final - min = {q[m]['drift']:.4g} ({100 * q[m]['relative_drift']:.2g}%)"
                for m in ("perceptron", "replacement")
            ),
            "holds": "yes"
            if not q["perceptron"]["levels_off"] and not q["replacement"]["levels_off"]
            else (
                "partly"
                if not (q["perceptron"]["levels_off"] and q["replacement"]["levels_off"])
                else "no"
            ),
        },
        {
            "claim": "Eq. 9: h <= l <= l~ <= h + T log n_actions",
            "ours": "h <= l~ <= l <= replacement at every iterate: "
            f"{summary['order_h_le_softbackup_le_nll_le_replacement']}; l <= l~ at every "
            f"iterate: {summary['paper_order_nll_le_softbackup']}",
            "holds": "yes" if summary["paper_order_nll_le_softbackup"] else "no (l~ <= l)",
        },
    ]
    return summary
