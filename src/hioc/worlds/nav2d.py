"""The 2-D navigation world of paper 000, Sec. 5.1 (the left panel of its Fig. 2).

A square 8-connected grid with one square obstacle in the middle, cost features = ``n_rbf``
randomly placed radial basis functions plus a constant, and ``n_examples`` demonstrations from one
start (bottom left) to one goal (top right). The paper's examples were drawn by hand "to
demonstrate stochasticity in the behavior"; ours are generated: each is a shortest path (unit
cost) through a random waypoint, half of them above-left of the obstacle and half below-right, at
different distances from it, so the demonstrations disagree about the route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hioc._validation import check_param
from hioc.graph import Graph
from hioc.planning import cost_to_go
from hioc.worlds.grid2d import GridWorld, rbf_features

__all__ = ["Nav2DWorld", "nav2d_world"]


@dataclass(frozen=True, eq=False)
class Nav2DWorld(GridWorld):
    """A :class:`~hioc.worlds.grid2d.GridWorld` with the start, the goal and the demonstrations.

    Attributes
    ----------
    start, goal : int
        Node ids (cell ``(r, c)`` is node ``r * size + c``).
    examples : tuple of array of int
        The demonstrations as node paths from ``start`` to ``goal``.
    """

    start: int
    goal: int
    examples: tuple[np.ndarray, ...]

    @property
    def n_decisions(self) -> int:
        """Number of decisions (edges) in all the demonstrations together."""
        return int(sum(p.size - 1 for p in self.examples))


def nav2d_world(
    size: int = 32,
    n_rbf: int = 14,
    rbf_width: float = 0.12,
    n_examples: int = 10,
    *,
    rng: np.random.Generator,
) -> Nav2DWorld:
    """Build the Sec. 5.1 world: grid, central obstacle, RBF features and the demonstrations.

    Parameters
    ----------
    size : int
        Side of the square grid in cells, >= 8.
    n_rbf : int
        Number of radial basis features (the paper: 14), centred on random free cells (jittered
        by up to half a cell), >= 0.
    rbf_width : float
        RBF width as a fraction of ``size``, > 0.
    n_examples : int
        Number of demonstrations (the paper: 10), >= 1.
    rng : numpy.random.Generator
        Source of the RBF centres and the waypoints.

    Returns
    -------
    Nav2DWorld
        The obstacle covers rows and columns ``round(0.38 size)`` to ``round(0.62 size) - 1``;
        the start is cell ``(size - 3, 2)``, the goal ``(2, size - 3)``.
    """
    check_param("nav2d_world", "size", size, int, 8, None, closed="left")
    check_param("nav2d_world", "n_rbf", n_rbf, int, 0, None, closed="left")
    check_param("nav2d_world", "rbf_width", rbf_width, float, 0.0, None)
    check_param("nav2d_world", "n_examples", n_examples, int, 1, None, closed="left")
    n = int(size)
    blocked = np.zeros((n, n), dtype=bool)
    lo, hi = round(0.38 * n), round(0.62 * n)
    blocked[lo:hi, lo:hi] = True
    free = np.argwhere(~blocked)
    centres = free[rng.choice(free.shape[0], size=n_rbf, replace=False)].astype(float)
    centres += rng.uniform(-0.5, 0.5, centres.shape)
    cells = rbf_features((n, n), centres, rbf_width * n)
    graph = Graph.from_grid((n, n), cells, connectivity=8, blocked=blocked)
    start = (n - 3) * n + 2  # bottom left
    goal = 2 * n + (n - 3)  # top right
    unit = graph.edge_costs(np.r_[np.zeros(n_rbf), 1.0])  # path length
    to_goal = cost_to_go(graph, unit, goal)
    band = max(lo - 2, 1)  # free rows/cols between the border and the obstacle
    examples = []
    for i in range(n_examples):
        dr, dc = (int(v) for v in rng.integers(0, band, size=2))
        if i % 2 == 0:  # above-left of the obstacle
            r, c = lo - 1 - dr, lo - 1 - dc
        else:  # below-right
            r, c = hi + dr, hi + dc
        r, c = int(np.clip(r, 1, n - 2)), int(np.clip(c, 1, n - 2))
        waypoint = r * n + c
        leg1 = cost_to_go(graph, unit, waypoint).path(start)
        leg2 = to_goal.path(waypoint)
        path = np.concatenate([leg1, leg2[1:]])
        first = int(np.flatnonzero(path == goal)[0])  # a leg may touch the goal early
        examples.append(path[: first + 1])
    return Nav2DWorld(graph, cells, blocked, centres, start, goal, tuple(examples))
