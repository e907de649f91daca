"""The joint-space roadmap and the projection of a demonstration in 2-D (Figs. 2 and 3 of paper 002).

``hioc show roadmap-2d`` builds the graph of Algorithm 1 of paper 002 for a two-joint "arm": the
straight line from start to goal cut into waypoints, a Gaussian around each, wider and sampled more
towards the middle, 1,000 nodes inside the joint limits joined to their 5 nearest neighbours. It
draws the waypoint Gaussians as ellipses with their samples and a demonstration (Fig. 2), and the
graph with the demonstration and its projection onto the graph by the modified Dijkstra search of
Eq. 3 (Fig. 3), beside the plain shortest graph path for contrast.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.data import Demonstration
from hioc.errors import InvalidParameterError
from hioc.planning import cost_to_go
from hioc.roadmap import (
    DEFAULT_GAMMA,
    Roadmap,
    project_demonstration,
    projection_objective,
    sample_roadmap,
)
from hioc.runs.protocol import RunResult, markdown_table

__all__ = ["Config", "Roadmap2DResult", "run"]

# The 2-D joint space: joint 0 spans 2 pi (unit variance), joint 1 spans pi (variance 1/2).
LOWER = np.array([-np.pi, -np.pi / 2])
UPPER = np.array([np.pi, np.pi / 2])
START = np.array([-2.4, -0.9])
GOAL = np.array([2.4, 0.9])


@dataclass(frozen=True)
class Config:
    """Settings of the 2-D roadmap pictures.

    Attributes
    ----------
    seed : int
        Seed of the sampled nodes.
    n_nodes : int
        Nodes of the graph (Fig. 3 of 002: 1,000).
    k : int
        Nearest neighbours per node (Fig. 3 of 002: 5).
    n_waypoints : int
        Waypoints on the straight line (002: 21).
    sigma : float or None
        Variance of the kernel over waypoint indices; None for the library default ((m - 1) / 4)^2.
    gamma : float
        Weight of the transition length in the projection (Eq. 3).
    demo_points : int
        Points of the demonstration.
    bend : float
        How far the demonstration bulges sideways from the straight line, in radians.
    """

    seed: int = 0
    n_nodes: int = 1000
    k: int = 5
    n_waypoints: int = 21
    sigma: float | None = None
    gamma: float = DEFAULT_GAMMA
    demo_points: int = 80
    bend: float = 0.9

    @classmethod
    def quick(cls) -> Config:
        """A small, fast variant for CI."""
        return cls(n_nodes=300, demo_points=30)


@dataclass
class Roadmap2DResult(RunResult):
    """The roadmap, the demonstration, its projection and the shortest path."""

    config: Config
    roadmap: Roadmap
    demo: np.ndarray  # (T, 2)
    projection: Demonstration
    shortest: Demonstration

    def summary(self) -> dict[str, Any]:
        """Distances of the two graph paths to the demonstration and their lengths."""
        pos = self.roadmap.positions
        out: dict[str, Any] = {}
        for name, path in (("projection", self.projection), ("shortest_path", self.shortest)):
            pts = pos[path.nodes]
            out[name] = {
                "nodes": path.nodes.size,
                "length": float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))),
                "mean_distance_to_demo": float(_polyline_distance(pts, self.demo).mean()),
                "max_distance_to_demo": float(_polyline_distance(pts, self.demo).max()),
                "eq3_objective": projection_objective(
                    pos, path.nodes, self.demo, self.config.gamma
                ),
            }
        out["demo_length"] = float(np.sum(np.linalg.norm(np.diff(self.demo, axis=0), axis=1)))
        return out

    def to_dict(self) -> dict[str, Any]:
        rm = self.roadmap
        return {
            "config": asdict(self.config),
            "lower": LOWER,
            "upper": UPPER,
            "start": rm.start,
            "goal": rm.goal,
            "n_nodes": rm.n_nodes,
            "n_edges": rm.graph.n_edges,
            "min_degree": int(rm.graph.out_degree.min()),
            "sigma": rm.sigma,
            "joint_variances": rm.variances,
            "waypoint_scales": rm.scales,
            "waypoint_counts": rm.counts,
            "projection_nodes": self.projection.nodes,
            "shortest_path_nodes": self.shortest.nodes,
            "demo": self.demo,
            **self.summary(),
        }

    def to_markdown(self) -> str:
        rm, s = self.roadmap, self.summary()
        rows = [
            [
                label,
                s[key]["nodes"],
                s[key]["length"],
                s[key]["mean_distance_to_demo"],
                s[key]["max_distance_to_demo"],
                s[key]["eq3_objective"],
            ]
            for key, label in (
                ("projection", f"projection (Eq. 3, gamma = {self.config.gamma:g})"),
                ("shortest_path", "shortest graph path (joint-space length)"),
            )
        ]
        table = markdown_table(
            ["graph path", "nodes", "length (rad)", "mean dist. to demo", "max dist.", "Eq. 3"],
            rows,
        )
        counts = ", ".join(str(int(c)) for c in rm.counts)
        return (
            f"# Roadmap in 2-D (paper 002, Figs. 2 and 3; seed {self.config.seed})\n\n"
            f"Algorithm 1 of paper 002 in a 2-joint space, joint limits [-pi, pi] x [-pi/2, pi/2] "
            f"(joint variances {rm.variances[0]:.3g} and {rm.variances[1]:.3g}): "
            f"{rm.scales.size} waypoints on the straight line from start to goal, kernel variance "
            f"sigma = {rm.sigma:g}, {rm.n_nodes} nodes (paper's Fig. 3: 1000) joined to their "
            f"{rm.k} nearest neighbours (paper: 5), {rm.graph.n_edges} directed edges, every node "
            f"with at least {int(rm.graph.out_degree.min())} neighbours.\n\n"
            f"Samples per waypoint, start to goal: {counts}.\n\n"
            f"The demonstration ({self.demo.shape[0]} points, length {s['demo_length']:.3g} rad) "
            "bulges away from the straight line; its projection (the modified Dijkstra search of "
            "Eq. 3) follows it, the shortest graph path does not:\n\n"
            f"{table}\n\n"
            "Distances are from each graph path's nodes to the demonstration's polyline, in "
            "radians.\n\n"
            "![Fig. 2: waypoint Gaussians](roadmap_2d_gaussians.png)\n\n"
            "![Fig. 3: graph and projection](roadmap_2d_projection.png)\n"
        )

    def figures(self, out_dir: Path) -> list[Path]:
        out_dir = Path(out_dir)
        return [
            _draw_gaussians(self, out_dir / "roadmap_2d_gaussians.png"),
            _draw_projection(self, out_dir / "roadmap_2d_projection.png"),
        ]


def run(config: Config | None = None, *, progress: bool = True) -> Roadmap2DResult:
    """Build the 2-D roadmap, a demonstration and its projection.

    Parameters
    ----------
    config : Config, optional
        Defaults to ``Config()``.
    progress : bool
        Unused (the run takes well under a second); kept for the common protocol.
    """
    config = Config() if config is None else config
    if not isinstance(config, Config):
        raise InvalidParameterError(
            "The 'config' parameter of roadmap-2d must be a roadmap_2d.Config or None. Got "
            f"{config!r} instead; pass roadmap_2d.Config() or roadmap_2d.Config.quick()."
        )
    owner = "roadmap_2d.Config"
    check_param(owner, "seed", config.seed, int, 0, None, closed="left")
    check_param(owner, "demo_points", config.demo_points, int, 2, None, closed="left")
    check_param(owner, "bend", config.bend, float, 0.0, None, closed="left")
    rng = np.random.default_rng(config.seed)
    roadmap = sample_roadmap(
        START,
        GOAL,
        LOWER,
        UPPER,
        n_nodes=config.n_nodes,
        k=config.k,
        n_waypoints=config.n_waypoints,
        sigma=config.sigma,
        rng=rng,
    )
    demo = make_demo(config.demo_points, config.bend)
    projection = project_demonstration(roadmap, demo, gamma=config.gamma)
    ctg = cost_to_go(roadmap.graph, roadmap.edge_lengths, roadmap.goal_node)
    shortest = Demonstration(roadmap.graph, ctg.path(roadmap.start_node))
    return Roadmap2DResult(config, roadmap, demo, projection, shortest)


def make_demo(n_points: int, bend: float) -> np.ndarray:
    """A smooth demonstration from START to GOAL that bulges ``bend`` to the left of the line.

    ``xi(t) = start + t (goal - start) + bend sin(pi t) n + 0.15 bend sin(3 pi t) n``, with ``n`` the
    unit normal of the line, clipped into the joint limits. Shape (n_points, 2).
    """
    check_param("make_demo", "n_points", n_points, int, 2, None, closed="left")
    check_param("make_demo", "bend", bend, float)  # finite: check_param refuses NaN and inf
    t = np.linspace(0.0, 1.0, n_points)[:, None]
    line = GOAL - START
    normal = np.array([-line[1], line[0]]) / np.linalg.norm(line)
    offset = bend * (np.sin(np.pi * t) + 0.15 * np.sin(3 * np.pi * t))
    return np.clip(START + t * line + offset * normal, LOWER, UPPER)


def _polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of every point (P, D) to the polyline (T, D) through its segments, shape (P,)."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    rel = points[:, None, :] - a[None]
    t = np.clip(np.sum(rel * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0, 1)
    nearest = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None, :] - nearest, axis=-1), axis=1)


def _axes(title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 5.2), dpi=130)
    ax.set_xlim(LOWER[0] - 0.1, UPPER[0] + 0.1)
    ax.set_ylim(LOWER[1] - 0.1, UPPER[1] + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("joint 1 (rad)")
    ax.set_ylabel("joint 2 (rad)")
    ax.set_title(title, fontsize=10)
    ax.add_patch(
        plt.Rectangle(
            LOWER, *(UPPER - LOWER), fill=False, ls="--", lw=0.8, ec="0.4", label="joint limits"
        )
    )
    return fig, ax, plt


def _draw_gaussians(result: Roadmap2DResult, path: Path) -> Path:
    from matplotlib.patches import Ellipse

    rm = result.roadmap
    fig, ax, plt = _axes(
        "Fig. 2 (002): 1-sigma ellipses of the waypoint Gaussians; darker = wider, more samples"
    )
    cmap = plt.get_cmap("Blues")
    for i in np.argsort(rm.scales):  # the widest drawn last, on top
        sd = np.sqrt(rm.scales[i] * rm.variances)
        shade = cmap(0.25 + 0.75 * rm.scales[i])
        # The 1-sigma ellipse of N(w_i, s_i Sigma): semi-axes sqrt(s_i Sigma_jj).
        ax.add_patch(Ellipse(rm.waypoints[i], 2 * sd[0], 2 * sd[1], fc=shade, alpha=0.10))
        ax.add_patch(Ellipse(rm.waypoints[i], 2 * sd[0], 2 * sd[1], fill=False, ec=shade, lw=1.1))
    pos = rm.positions
    ax.scatter(pos[:, 0], pos[:, 1], s=2.5, c="0.25", lw=0, alpha=0.7, label="sampled nodes")
    ax.plot(*rm.waypoints.T, "-o", color="tab:blue", ms=3, lw=1.5, label="straight line, waypoints")
    ax.plot(*result.demo.T, color="tab:green", lw=2.2, label="demonstration")
    _ends(ax, rm)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _draw_projection(result: Roadmap2DResult, path: Path) -> Path:
    from matplotlib.collections import LineCollection

    rm = result.roadmap
    g = rm.graph
    fig, ax, plt = _axes(
        f"Fig. 3 (002): {rm.n_nodes}-node {rm.k}-NN graph, a demonstration and its projection"
    )
    pos = rm.positions
    once = g.tails < g.heads  # one segment per undirected edge
    segs = np.stack([pos[g.tails[once]], pos[g.heads[once]]], axis=1)
    ax.add_collection(LineCollection(segs, colors="tab:blue", lw=0.4, alpha=0.45, label="graph"))
    ax.scatter(pos[:, 0], pos[:, 1], s=2, c="tab:blue", lw=0)
    ax.plot(*result.demo.T, color="tab:green", lw=2.5, label="demonstration")
    sp = pos[result.shortest.nodes]
    ax.plot(*sp.T, "--", color="tab:orange", lw=1.3, label="shortest graph path")
    pp = pos[result.projection.nodes]
    ax.plot(*pp.T, "-o", color="black", lw=1.6, ms=3, label="projection (Eq. 3)")
    _ends(ax, rm)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _ends(ax, rm: Roadmap) -> None:
    ax.plot(*rm.start, "s", color="tab:red", ms=7, label="start")
    ax.plot(*rm.goal, "*", color="tab:red", ms=11, label="goal")
