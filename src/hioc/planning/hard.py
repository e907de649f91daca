"""Hard cost-to-go: Dijkstra to a goal, shortest-path trees, and sums along them.

``J(s) = min over paths s -> goal of C(path)`` by a compiled Dijkstra over the in-edges,
the shortest-path tree it leaves (every node's successor on its cheapest path), a bounded search that
settles only the nodes a caller asks about, and the union of the shortest paths from a few nodes with a
push of mass down it (the feature counts ``F*`` of paper 000 for many nodes at once).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import dijkstra

from hioc.errors import InvalidParameterError, NoPathError
from hioc.graph import Graph
from hioc.planning import kernels as K
from hioc.planning.checks import check_costs, check_graph, check_node

__all__ = [
    "CostToGo",
    "PartialCostToGo",
    "PathUnion",
    "cost_to_go",
    "partial_cost_to_go",
    "path_union",
    "tree_depth",
]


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
    n_edges : int
        E, the number of edges of the graph (the length :meth:`accumulate` expects).
    """

    values: np.ndarray
    next_node: np.ndarray
    next_edge: np.ndarray
    order: np.ndarray
    depth: np.ndarray
    goal: int
    n_edges: int

    def path(self, start: int) -> np.ndarray:
        """Node sequence of the shortest path from ``start`` to the goal."""
        n = self.values.size
        if (
            isinstance(start, bool)
            or not isinstance(start, (int, np.integer))
            or not 0 <= start < n
        ):
            raise InvalidParameterError(
                f"start node {start!r} is not a node of the graph (ids 0..{n - 1})."
            )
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
        if edge_values.ndim not in (1, 2) or edge_values.shape[0] != self.n_edges:
            raise InvalidParameterError(
                f"edge_values must have shape ({self.n_edges},) or ({self.n_edges}, k), one row per "
                f"edge; got {edge_values.shape}."
            )
        flat = edge_values.reshape(edge_values.shape[0], -1)
        out = np.full((self.values.size, flat.shape[1]), np.nan)
        # One pass in `order`, where every node comes after its successor.
        K.tree_accumulate(self.order, self.next_node, self.next_edge, flat, out)
        return out.reshape((self.values.size, *edge_values.shape[1:]))


def cost_to_go(graph: Graph, costs: Any, goal: int) -> CostToGo:
    """Hard cost-to-go to ``goal`` by Dijkstra over the in-edges (compiled, an indexed binary heap).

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
    n = graph.n_nodes
    values = np.empty(n)
    next_node = np.empty(n, dtype=np.int64)
    next_edge = np.empty(n, dtype=np.int64)
    depth = np.empty(n, dtype=np.int64)
    settle = np.empty(n, dtype=np.int64)
    rev_indptr, rev_edges, rev_tails = graph.reverse
    n_reach = dijkstra_to_goal(
        rev_indptr,
        rev_edges,
        rev_tails,
        c[rev_edges],
        goal,
        values,
        next_node,
        next_edge,
        depth,
        settle,
    )
    if c.size and float(c.max()) * max(n - 1, 1) >= np.finfo(np.float64).max:
        _check_no_overflow(graph, goal, values, np.isfinite(values))
    # By (J, depth): a successor has J no larger and depth one less, so it always comes first, even
    # across zero-cost ties; the goal (J = 0, depth 0) is first. Dijkstra settles by J already;
    # only ties in J need the sort (ties in both broken by node id).
    order = settle[:n_reach]
    j = values[order]
    if np.any(j[1:] == j[:-1]):
        reachable = np.sort(order)
        order = reachable[np.lexsort((depth[reachable], values[reachable]))]
    return CostToGo(values, next_node, next_edge, order, depth, goal, graph.n_edges)


def _check_no_overflow(graph: Graph, goal: int, values: np.ndarray, reach: np.ndarray) -> None:
    """Raise if a node that reaches the goal got J = inf: its path's cost overflowed float64."""
    lost = np.flatnonzero(graph.reaching(goal) & ~reach)
    if lost.size:
        raise InvalidParameterError(
            f"costs overflow: node {int(lost[0])} reaches the goal {goal}, but the cost of its "
            f"cheapest path exceeds the float64 range ({np.finfo(np.float64).max:.3g}). Rescale "
            "the costs (smaller weights or features)."
        )


def tree_depth(next_node: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Edges from every node to the root along a tree (-1 where ``reach`` is False).

    ``next_node`` (N,) is every node's successor (-1 at the root and outside the tree). Pointer
    jumping: every round doubles how far each node's ancestor pointer reaches, so ``O(N log depth)``
    work instead of ``O(N depth)`` for a level-by-level pass (road networks have trees 1,000 deep).
    """
    has_next = next_node >= 0
    ancestor = np.where(has_next, next_node, np.arange(next_node.size))
    dist = has_next.astype(np.int64)
    while True:
        jump = ancestor[ancestor]
        if np.array_equal(jump, ancestor):
            break
        dist = dist + dist[ancestor]
        ancestor = jump
    return np.where(reach, dist, -1)


# --------------------------------------------------------------------------------- bounded search
@dataclass(frozen=True, eq=False)
class PartialCostToGo:
    """The hard cost-to-go of the nodes settled by a bounded Dijkstra search from the goal.

    Attributes
    ----------
    values : array of float, shape (N,)
        ``J(s)`` for every node settled within :attr:`limit` (exact there); ``inf`` beyond it and
        where the goal cannot be reached.
    next_node : array of int, shape (N,)
        Successor on the shortest path of every settled node; -1 at the goal and elsewhere.
    limit : float
        The distance limit of the search that settled every target (``inf`` if none sufficed).
    needed : float
        The largest ``J`` among the finite targets: a limit a little above it serves the next
        search with similar costs.
    goal : int
    """

    values: np.ndarray
    next_node: np.ndarray
    limit: float
    needed: float
    goal: int


def partial_cost_to_go(
    graph: Graph,
    costs: Any,
    goal: int,
    targets: Any,
    *,
    limit: float = np.inf,
    adjacency: sp.csr_matrix | None = None,
) -> PartialCostToGo:
    """Exact hard cost-to-go of ``targets`` by a Dijkstra search that stops early.

    The search from ``goal`` on the reversed graph stops at distance ``limit`` (nodes farther away are
    not settled). If a target is left unsettled, the limit grows (``4 limit + 1`` twice, then no limit)
    and the search reruns, so the values of the targets are always exact: ``inf`` only where the goal
    cannot be reached at all. A caller that solves similar costs again (the steps of a fit) passes
    ``limit`` a little above the previous result's :attr:`PartialCostToGo.needed`.

    Parameters
    ----------
    graph : Graph
    costs : array of float, shape (E,), or None
        Non-negative edge costs; None when ``adjacency`` is given.
    goal : int
    targets : array of int, shape (Q,)
        The nodes whose values are needed.
    limit : float
        The first distance limit to try (default: none).
    adjacency : scipy CSR matrix, optional
        ``graph.reverse_adjacency(costs)`` of already checked costs, built once and reused for
        several goals of the same graph; ``costs`` is then not read.

    Returns
    -------
    PartialCostToGo
    """
    check_graph(graph)
    if adjacency is None:
        adjacency = graph.reverse_adjacency(check_costs(graph, costs))
    elif not sp.issparse(adjacency) or adjacency.shape != (graph.n_nodes,) * 2:
        raise InvalidParameterError(
            f"adjacency must be graph.reverse_adjacency(costs), an ({graph.n_nodes}, "
            f"{graph.n_nodes}) sparse matrix; got {type(adjacency).__name__}."
        )
    goal = check_node(graph, goal, "goal")
    query = np.asarray(targets)
    if query.ndim != 1 or not (query.size == 0 or np.issubdtype(query.dtype, np.integer)):
        raise InvalidParameterError(
            f"targets must be a 1-D int array of node ids; got {targets!r}."
        )
    if query.size and (query.min() < 0 or query.max() >= graph.n_nodes):
        raise InvalidParameterError(
            f"targets must be node ids 0..{graph.n_nodes - 1}; got ids {query.min()}..{query.max()}."
        )
    limit = float(limit)
    if not limit >= 0:
        raise InvalidParameterError(f"limit must be a non-negative float or inf; got {limit!r}.")
    for retry in range(4):
        values, pred = dijkstra(
            adjacency, directed=True, indices=goal, return_predecessors=True, limit=limit
        )
        jq = values[query]
        if np.all(np.isfinite(jq)) or not np.isfinite(limit):
            break
        limit = 4.0 * limit + 1.0 if retry < 2 else np.inf  # too tight: widen
    finite = jq[np.isfinite(jq)]
    next_node = np.where(np.isfinite(values), pred, -1).astype(np.int64)
    next_node[goal] = -1
    needed = float(finite.max()) if finite.size else 0.0
    return PartialCostToGo(values, next_node, limit, needed, goal)


# ------------------------------------------------------------------------------ unions of paths
@dataclass(frozen=True, eq=False)
class PathUnion:
    """The union of the shortest paths from some nodes to the goal: a small in-tree.

    Attributes
    ----------
    nodes : array of int, shape (U,)
        Sorted node ids on the paths (the goal included).
    parent : array of int, shape (U,)
        Position in ``nodes`` of every node's successor; ``U`` (a sink) for the goal.
    edge : array of int, shape (U,)
        Edge id to the successor; -1 for the goal.
    """

    nodes: np.ndarray
    parent: np.ndarray
    edge: np.ndarray

    @property
    def size(self) -> int:
        """U, the number of nodes on the paths."""
        return int(self.nodes.size)

    def index(self, nodes: np.ndarray) -> np.ndarray:
        """Positions of ``nodes`` (all on the paths) in :attr:`nodes`."""
        return np.searchsorted(self.nodes, nodes)

    def push(self, mass: np.ndarray, visits: np.ndarray) -> None:
        """Add to ``visits`` (E,) the edge counts when every node sends ``mass`` (U,) to the goal.

        Subtree sums by doubling: ``sum_{j < 2^K} P^j = prod_k (I + P^(2^k))`` with ``P`` the push
        to the successor, so K = log2(depth) vectorised passes (no loop over the depth).
        """
        u = self.size
        total = np.append(np.asarray(mass, dtype=np.float64), 0.0)  # last slot: the sink
        anc = np.append(self.parent, u)
        while True:
            total += np.bincount(anc, weights=total, minlength=u + 1)
            total[u] = 0.0
            jump = anc[anc]
            if np.all(jump == u):
                break
            anc = jump
        keep = self.edge >= 0
        np.add.at(visits, self.edge[keep], total[:u][keep])


def path_union(graph: Graph, goal: int, next_node: np.ndarray, query: np.ndarray) -> PathUnion:
    """The union of the tree paths from the ``query`` nodes (Q,) to ``goal``.

    ``next_node`` (N,) is a shortest-path tree's successor array (:attr:`CostToGo.next_node` or
    :attr:`PartialCostToGo.next_node`); every query node must be in the tree. The walk takes one step
    along every path at once and stops where a path joins one already found.
    """
    query = np.asarray(query, dtype=np.int64)
    outside = query[(query != goal) & (next_node[query] < 0)]
    if outside.size:
        raise NoPathError(
            f"node {int(outside[0])} has no shortest path to the goal {goal} in this tree; search "
            "with a larger limit or pick nodes that reach the goal."
        )
    marked = np.zeros(graph.n_nodes, dtype=bool)
    marked[goal] = True
    frontier = query[query != goal]
    marked[frontier] = True
    while frontier.size:  # at most Q walkers (paths that meet go on as repeats, never more)
        step = next_node[frontier]
        step = step[~marked[step]]
        marked[step] = True
        frontier = step
    nodes = np.flatnonzero(marked)  # sorted, as np.unique of the nodes found
    succ = next_node[nodes]
    is_goal = nodes == goal
    parent = np.searchsorted(nodes, np.where(is_goal, goal, succ))
    parent[is_goal] = nodes.size
    edge = np.full(nodes.size, -1, dtype=np.int64)
    edge[~is_goal] = graph.edge_ids(nodes[~is_goal], succ[~is_goal])
    return PathUnion(nodes, parent, edge)


# ---------------------------------------------------------------------------- the compiled search
@njit(cache=True)
def dijkstra_to_goal(rev_indptr, rev_edges, rev_tails, rev_costs, goal, dist, next_node, next_edge,
                     depth, order):  # fmt: skip
    """Dijkstra from ``goal`` over the in-edges (an indexed binary heap, decrease-key in place).

    ``rev_costs`` are the edge costs in reverse-CSR order (``costs[rev_edges]``: streamed, where
    ``costs[rev_edges[j]]`` would miss the cache on every edge).

    Fills ``dist`` (N,) with the cost to the goal (``inf`` where unreachable), ``next_node`` and
    ``next_edge`` (N,) with the successor and the edge to it on a cheapest path (-1 at the goal and
    where unreachable), ``depth`` (N,) with the number of edges of that path (-1 where unreachable)
    and ``order`` (N,) with the nodes in the order they settle (non-decreasing ``dist``). Each
    tentative cost is ``dist[v] + c_e`` and replaces the old one only when strictly smaller, so
    ``dist`` is the exact floating-point fixed point whatever the heap's tie order. Returns the
    number of settled nodes.
    """
    n = dist.size
    for v in range(n):
        dist[v] = np.inf
        next_node[v] = -1
        next_edge[v] = -1
        depth[v] = -1
    pos = np.full(n, -1, dtype=np.int64)  # heap position, -1: not in the heap
    heap = np.empty(n, dtype=np.int64)
    size = 1
    heap[0] = goal
    pos[goal] = 0
    dist[goal] = 0.0
    depth[goal] = 0
    settled = 0
    while size > 0:
        v = heap[0]
        pos[v] = -2  # settled
        order[settled] = v
        settled += 1
        size -= 1
        if size > 0:  # move the last leaf to the root and sift it down
            last = heap[size]
            key = dist[last]
            i = 0
            while True:
                child = 2 * i + 1
                if child >= size:
                    break
                if child + 1 < size and dist[heap[child + 1]] < dist[heap[child]]:
                    child += 1
                if dist[heap[child]] < key:
                    heap[i] = heap[child]
                    pos[heap[i]] = i
                    i = child
                else:
                    break
            heap[i] = last
            pos[last] = i
        dv = dist[v]
        for j in range(rev_indptr[v], rev_indptr[v + 1]):
            u = rev_tails[j]
            if pos[u] == -2:
                continue
            nd = dv + rev_costs[j]
            if nd < dist[u]:
                dist[u] = nd
                next_node[u] = v
                next_edge[u] = rev_edges[j]
                depth[u] = depth[v] + 1
                i = pos[u]
                if i == -1:  # a new leaf
                    i = size
                    size += 1
                while i > 0:  # sift up
                    parent = (i - 1) >> 1
                    w = heap[parent]
                    if dist[w] <= nd:
                        break
                    heap[i] = w
                    pos[w] = i
                    i = parent
                heap[i] = u
                pos[u] = i
    return settled
