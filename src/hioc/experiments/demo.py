"""2-D navigation demo: learn a hidden cost map from sampled demonstrations with MaxEnt IOC.

A grid world with obstacles has a hidden true cost, a positive mix of radial basis features and a
constant (as in paper 000, Sec. 5.1). Demonstrations are sampled from the true MaxEnt path
distribution between random start / goal pairs; MaxEnt IOC is fitted on some pairs and judged on
withheld ones: its held-out negative log-likelihood beside the true model's (the best possible) and a
uniform random walk's, the match of demonstrated and expected feature counts, and the cosine
similarity of the learned and true weights.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hioc.data import Demonstration
from hioc.estimators.maxent import MaxEntIOC, maxent_objective
from hioc.planning import cost_to_go, sample_paths
from hioc.runs.protocol import RunResult, markdown_table
from hioc.worlds.grid2d import GridWorld, random_grid_world


@dataclass(frozen=True)
class Config:
    """Settings of the demo (defaults: the full run, a few seconds on 2 cores).

    Attributes
    ----------
    size : int
        Side of the square grid in cells.
    n_rbf : int
        Number of random radial basis features of the hidden cost (plus a constant).
    n_train_pairs : int
        Start-goal pairs whose demonstrations train the model.
    n_test_pairs : int
        Start-goal pairs whose demonstrations are held out (the test set).
    demos_per_pair : int
        Demonstrations sampled from the true model for every pair.
    optimizer : str
        ``"lbfgs"`` or ``"eg"`` (exponentiated gradient).
    max_iter : int
        Iteration limit of the fit.
    seed : int
        Seed of the world, the true cost and the demonstrations.
    """

    size: int = 32
    n_rbf: int = 8
    n_train_pairs: int = 12
    n_test_pairs: int = 8
    demos_per_pair: int = 5
    optimizer: str = "lbfgs"
    max_iter: int = 200
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """A smaller grid and fewer demonstrations (a few seconds)."""
        return cls(size=20, n_train_pairs=8, n_test_pairs=4, demos_per_pair=4, max_iter=100)


@dataclass
class Result(RunResult):
    config: Config
    world: GridWorld
    true_weights: np.ndarray
    weights: np.ndarray
    train: list[Demonstration]
    test: list[Demonstration]
    nll: dict[str, float]
    feature_match: float
    cosine: float
    fit_seconds: float
    history: list[dict[str, Any]]
    samples: list[np.ndarray]

    def to_dict(self) -> dict[str, Any]:
        return {
            "experiment": "demo",
            "config": asdict(self.config),
            "heldout_nll": self.nll,
            "feature_count_relative_error": self.feature_match,
            "weight_cosine_similarity": self.cosine,
            "true_weights": self.true_weights,
            "learned_weights": self.weights,
            "fit_seconds": self.fit_seconds,
            "iterations": len(self.history) - 1,
            "n_train_demos": len(self.train),
            "n_test_demos": len(self.test),
            "graph": {"nodes": self.world.graph.n_nodes, "edges": self.world.graph.n_edges},
        }

    def to_markdown(self) -> str:
        rows = [
            ["true cost (best possible)", self.nll["true"]],
            ["MaxEnt IOC (fitted)", self.nll["fitted"]],
            ["uniform random walk (not conditioned on reaching the goal)", self.nll["random_walk"]],
        ]
        return "\n".join(
            [
                "# hioc demo: MaxEnt IOC on a 2-D navigation grid",
                "",
                f"{self.world.shape[0]} x {self.world.shape[1]} grid, {self.world.graph.n_edges} "
                f"edges, {len(self.train)} training and {len(self.test)} held-out demonstrations "
                f"from {self.config.n_train_pairs} / {self.config.n_test_pairs} start-goal pairs.",
                "",
                "Held-out negative log-likelihood per demonstration (lower is better):",
                "",
                markdown_table(["model", "NLL"], rows),
                "",
                f"- cosine similarity of learned and true weights: {self.cosine:.4f}",
                f"- feature counts, |demonstrated - expected| / |demonstrated| on the training set: "
                f"{self.feature_match:.2e}",
                f"- fit: {len(self.history) - 1} {self.config.optimizer} iterations in "
                f"{self.fit_seconds:.2f} s",
            ]
        )

    def figures(self, out_dir: Path) -> list[Path]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        world = self.world
        true_map = world.cost_map(self.true_weights)
        learned_map = world.cost_map(self.weights)
        vmax = np.nanpercentile(np.concatenate([true_map.ravel(), learned_map.ravel()]), 99)
        fig, axes = plt.subplots(2, 2, figsize=(10, 10), constrained_layout=True)

        obstacle = "#3a3a3a"

        def draw(ax, image, title):
            from matplotlib.colors import ListedColormap

            im = ax.imshow(image, cmap="viridis", vmin=0, vmax=vmax, origin="upper")
            ax.imshow(
                np.where(world.blocked, 1.0, np.nan), cmap=ListedColormap([obstacle]), vmin=0,
                vmax=1,
            )  # fmt: skip
            ax.set_title(title)
            ax.set_xticks([])
            ax.set_yticks([])
            return im

        def paths(ax, node_paths, color, alpha, lw=1.2):
            for p in node_paths:
                rc = np.array([world.cell(n) for n in p])
                ax.plot(rc[:, 1], rc[:, 0], color=color, alpha=alpha, lw=lw)
                ax.plot(rc[0, 1], rc[0, 0], "o", color="white", mec="k", ms=6)
                ax.plot(rc[-1, 1], rc[-1, 0], "*", color="red", mec="k", ms=11)

        def legend(ax, lines):
            from matplotlib.lines import Line2D
            from matplotlib.patches import Patch

            handles = [Line2D([], [], color=c, lw=w, label=t) for t, c, w in lines]
            handles += [
                Line2D([], [], ls="", marker="o", color="white", mec="k", ms=6, label="start"),
                Line2D([], [], ls="", marker="*", color="red", mec="k", ms=11, label="goal"),
                Patch(color=obstacle, label="obstacle"),
            ]
            ax.legend(
                handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=3,
                fontsize=8, facecolor="#6a6a6a", labelcolor="white", framealpha=1.0,
            )  # fmt: skip

        im = draw(axes[0, 0], true_map, "true cost (hidden from the learner)")
        draw(axes[0, 1], learned_map, f"learned cost (cosine similarity {self.cosine:.3f})")
        draw(axes[1, 0], true_map, f"{len(self.train)} training demonstrations, on the true cost")
        paths(axes[1, 0], [d.nodes for d in self.train], "white", 0.6)
        legend(axes[1, 0], [("training demonstration", "white", 1.2)])
        draw(
            axes[1, 1], learned_map,
            f"{len(self.samples)} paths sampled from the learned model\nfor a held-out start-goal pair",
        )  # fmt: skip
        paths(axes[1, 1], self.samples, "orange", 0.7)
        paths(axes[1, 1], [self.test[0].nodes], "white", 1.0, lw=2.0)
        legend(
            axes[1, 1],
            [
                ("held-out demonstration", "white", 2.0),
                ("sampled from the learned model", "orange", 1.2),
            ],
        )
        fig.colorbar(im, ax=axes, shrink=0.6, label="cost of entering a cell (one scale for all)")
        path = out_dir / "demo.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)

        fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
        ax.plot(
            [h["iteration"] for h in self.history],
            [h["loss"] for h in self.history],
            "o-",
            label="MaxEnt IOC iterates",
        )
        ax.axhline(self.nll["train_true"], color="k", ls="--", label="true weights (training NLL)")
        ax.set_xlabel("iteration")
        ax.set_ylabel("training NLL per demonstration")
        ax.set_title(
            f"MaxEnt IOC fit ({self.config.optimizer}): training NLL of every iterate", fontsize=10
        )
        ax.legend()
        curve = out_dir / "demo_convergence.png"
        fig.savefig(curve, dpi=110)
        plt.close(fig)
        return [path, curve]


def _random_walk_nll(demos: list[Demonstration]) -> float:
    """Mean NLL of the demonstrations under a walk that picks every out-edge uniformly."""
    return float(np.mean([np.log(d.graph.out_degree[d.nodes[:-1]]).sum() for d in demos]))


def _pairs(world: GridWorld, costs: np.ndarray, n: int, rng: np.random.Generator):
    """``n`` start-goal pairs of free cells, connected and at least a third of the grid apart."""
    free = world.free_cells()
    min_dist = min(world.shape) / 3
    pairs: list[tuple[int, int]] = []
    while len(pairs) < n:
        start, goal = (int(x) for x in rng.choice(free, 2, replace=False))
        if np.hypot(*np.subtract(world.cell(start), world.cell(goal))) < min_dist:
            continue
        if np.isfinite(cost_to_go(world.graph, costs, goal).values[start]):
            pairs.append((start, goal))
    return pairs


def run(config: Config, *, progress: bool = True) -> Result:
    """Build the world, sample demonstrations, fit MaxEnt IOC and evaluate it."""
    rng = np.random.default_rng(config.seed)
    world = random_grid_world((config.size, config.size), config.n_rbf, rng)
    true_w = np.concatenate([rng.uniform(1.0, 4.0, config.n_rbf), [2.5]])
    graph = world.graph
    costs = graph.edge_costs(true_w)
    pairs = _pairs(world, costs, config.n_train_pairs + config.n_test_pairs, rng)

    def demos_for(chosen):
        out = []
        for start, goal in chosen:
            for nodes in sample_paths(graph, costs, start, goal, config.demos_per_pair, rng):
                out.append(Demonstration(graph, nodes))
        return out

    train = demos_for(pairs[: config.n_train_pairs])
    test = demos_for(pairs[config.n_train_pairs :])
    t0 = time.perf_counter()
    model = MaxEntIOC(optimizer=config.optimizer, max_iter=config.max_iter, progress=progress)
    model.fit(train)
    fit_seconds = time.perf_counter() - t0
    _, grad = maxent_objective(model.weights_, train)
    demo_counts = np.mean([d.feature_counts() for d in train], axis=0)
    nll = {
        "fitted": float(-model.log_likelihood(test).mean()),
        "true": float(maxent_objective(true_w, test)[0]),
        "random_walk": _random_walk_nll(test),
        "train_fitted": float(model.loss_),
        "train_true": float(maxent_objective(true_w, train)[0]),
    }
    cosine = float(
        model.weights_ @ true_w / np.linalg.norm(model.weights_) / np.linalg.norm(true_w)
    )
    start, goal = test[0].start, test[0].goal
    samples = model.sample(graph, start, goal, 8, rng)
    return Result(
        config, world, true_w, model.weights_, train, test, nll,
        float(np.linalg.norm(grad) / np.linalg.norm(demo_counts)), cosine, fit_seconds,
        model.history_, samples,
    )  # fmt: skip
