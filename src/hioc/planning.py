"""The inference engine: hard and soft cost-to-go, visitation, sampling and path probabilities.

Everything here is about one distribution. For edge costs ``c >= 0`` and a goal node ``g``, the MaxEnt
path distribution from a start ``s`` is

    P(path) = exp(-C(path)) / Z(s),        Z(s) = sum over paths s -> g of exp(-C(path)),

over all paths that start at ``s`` and end on their *first* arrival at ``g`` (the goal is absorbing),
with at most ``horizon`` edges when a horizon is given (Ziebart et al. 2008's finite-horizon form).
``C(path)`` is the sum of the path's edge costs.

* :func:`cost_to_go` gives the hard cost-to-go ``J(s) = min C(path)`` (Dijkstra) and the shortest-path
  tree; the most likely path is the shortest one.
* :func:`soft_cost_to_go` gives ``V(s) = -log Z(s)``, the soft cost-to-go, which satisfies the soft
  Bellman equation ``V(s) = softmin_{e = (s, t)} (c_e + V(t))`` with ``V(g) = 0`` and
  ``softmin x = -log sum exp(-x)``. It always lies below ``J`` and tends to ``J`` as costs are scaled up.
* :func:`expected_edge_visits` gives the expected number of traversals of every edge, which makes the
  MaxEnt gradient: demonstrated feature counts minus expected feature counts.
* :func:`sample_paths`, :func:`most_likely_path` and :func:`path_log_probability` complete the set.

For an infinite horizon ``Z`` is finite only while the weighted adjacency ``exp(-c)`` has spectral
radius below one; otherwise :func:`soft_cost_to_go` raises :class:`hioc.DivergenceError`. All soft
quantities are computed in log space, shifted by the hard minimum, and warm-started from ``J``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from hioc.errors import InvalidParameterError, NoPathError
from hioc.graph import Graph

__all__ = ["CostToGo", "check_costs", "check_node", "cost_to_go"]


def check_costs(graph: Graph, costs: Any) -> np.ndarray:
    """Validate edge costs for ``graph``: shape (E,), finite, non-negative. Returns float64 (E,)."""
    c = np.asarray(costs, dtype=np.float64)
    if c.shape != (graph.n_edges,):
        raise InvalidParameterError(
            f"costs must have shape ({graph.n_edges},), one per edge; got {c.shape}."
        )
    if c.size:
        if not np.all(np.isfinite(c)):
            bad = int(np.flatnonzero(~np.isfinite(c))[0])
            raise InvalidParameterError(
                f"costs must be finite; edge {bad} has cost {c[bad]}. Block an edge by removing it "
                "from the graph instead."
            )
        lo = int(np.argmin(c))
        if c[lo] < 0:
            raise InvalidParameterError(
                f"costs must be non-negative; edge {lo} has cost {c[lo]:.6g}. Shift the features or "
                "keep the weights positive (exponentiated gradient or L-BFGS with positive=True)."
            )
    return c


def check_node(graph: Graph, node: Any, name: str) -> int:
    """Validate a node id of ``graph`` and return it as int."""
    if isinstance(node, bool) or not isinstance(node, (int, np.integer)):
        raise InvalidParameterError(f"{name} must be an int node id; got {node!r}.")
    if not 0 <= node < graph.n_nodes:
        raise InvalidParameterError(
            f"{name} node {node} is not a node of the graph (ids 0..{graph.n_nodes - 1})."
        )
    return int(node)


@dataclass(frozen=True, eq=False)
class CostToGo:
    """The hard cost-to-go to one goal and its shortest-path tree.

    Attributes
    ----------
    values : array of float, shape (N,)
        ``J(s)``, the cost of the cheapest path from ``s`` to the goal; ``inf`` where the goal cannot
        be reached.
    next_node : array of int, shape (N,)
        Successor of every node on its shortest path; -1 at the goal and where unreachable.
    next_edge : array of int, shape (N,)
        Edge id of that step; -1 at the goal and where unreachable.
    order : array of int, shape (R,)
        The R nodes that reach the goal, by increasing ``J`` (the goal first, ties broken by depth):
        every node comes after its successor.
    depth : array of int, shape (N,)
        Number of edges on every node's shortest path; -1 where unreachable.
    goal : int
    """

    values: np.ndarray
    next_node: np.ndarray
    next_edge: np.ndarray
    order: np.ndarray
    depth: np.ndarray
    goal: int

    def path(self, start: int) -> np.ndarray:
        """Node sequence of the shortest path from ``start`` to the goal."""
        if not np.isfinite(self.values[start]):
            raise NoPathError(
                f"the goal {self.goal} cannot be reached from node {start}; pick a start in the "
                "goal's connected part of the graph or add edges."
            )
        nodes = [int(start)]
        while nodes[-1] != self.goal:
            nodes.append(int(self.next_node[nodes[-1]]))
        return np.asarray(nodes, dtype=np.int64)

    def accumulate(self, edge_values: np.ndarray) -> np.ndarray:
        """Sum ``edge_values`` (E,) or (E, k) along every node's shortest path.

        Returns (N,) or (N, k); the goal gets 0 and unreachable nodes ``nan``. One pass over the tree
        in :attr:`order` (no search per node).
        """
        edge_values = np.asarray(edge_values, dtype=np.float64)
        out = np.full((self.values.size, *edge_values.shape[1:]), np.nan)
        out[self.goal] = 0.0
        # Level by level from the goal: a node's sum is its first edge plus its successor's sum.
        by_depth = self.order[np.argsort(self.depth[self.order], kind="stable")]
        bounds = np.searchsorted(self.depth[by_depth], np.arange(1, self.depth.max() + 2))
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            level = by_depth[lo:hi]
            out[level] = edge_values[self.next_edge[level]] + out[self.next_node[level]]
        return out


def cost_to_go(graph: Graph, costs: Any, goal: int) -> CostToGo:
    """Hard cost-to-go to ``goal`` by Dijkstra on the reversed graph (scipy.sparse.csgraph).

    Parameters
    ----------
    graph : Graph
    costs : array of float, shape (E,)
        Non-negative edge costs.
    goal : int

    Returns
    -------
    CostToGo
        ``J`` (N,), the shortest-path successors and the settle order.
    """
    c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    rev_indptr, rev_edges, rev_tails = graph.reverse
    reversed_adj = sp.csr_matrix(
        (c[rev_edges], rev_tails, rev_indptr), shape=(graph.n_nodes, graph.n_nodes)
    )
    values, pred = dijkstra(reversed_adj, directed=True, indices=goal, return_predecessors=True)
    reach = np.isfinite(values)
    next_node = np.where(reach, pred, -1).astype(np.int64)
    next_node[goal] = -1
    has_next = next_node >= 0
    next_edge = np.full(graph.n_nodes, -1, dtype=np.int64)
    nodes = np.flatnonzero(has_next)
    next_edge[nodes] = graph.edge_ids(nodes, next_node[nodes])
    reachable = np.flatnonzero(reach)
    order = reachable[np.argsort(values[reachable], kind="stable")]
    # Put the goal first even if other nodes tie with it at J = 0 through zero-cost edges.
    order = np.concatenate([[goal], order[order != goal]])
    # Successors must precede their predecessors; with zero-cost ties a stable sort by J alone may
    # not ensure it, so order by (J, depth in the tree).
    depth = _tree_depth(next_node, order)
    order = order[np.lexsort((depth[order], values[order]))]
    return CostToGo(values, next_node, next_edge, order.astype(np.int64), depth, goal)


def _tree_depth(next_node: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Number of edges from every reachable node to the goal along the tree."""
    depth = np.full(next_node.size, -1, dtype=np.int64)
    depth[order[0]] = 0
    pending = order[1:]
    # Resolve depths level by level (vectorised): a node's depth is its successor's plus one.
    while pending.size:
        succ_depth = depth[next_node[pending]]
        ready = succ_depth >= 0
        depth[pending[ready]] = succ_depth[ready] + 1
        pending = pending[~ready]
    return depth
