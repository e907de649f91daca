"""The renumbered graph of one goal, built once per (graph, goal) and reused for every cost vector.

The infinite-horizon solvers sweep the nodes that reach the goal in an order where information from
the goal crosses the graph in one sweep, on a CSR renumbered in that order (memory is then read
nearly in sequence). :class:`GoalLayout` is that renumbering for the breadth-first (hop) order from
the goal over the in-edges: it depends only on the graph's structure and the goal, never on costs,
so it is computed once per :class:`hioc.Graph` (immutable) and goal and kept in a small cache beside
the graph (:func:`goal_layout`). A fit that evaluates the MaxEnt gradient a hundred times at new
weights pays for it once; each call then needs one pass over the edges for its coefficients
(:func:`layout_pass`) and the sweeps.

On the paper-sized roadmap (210,000 nodes, 4.2M edges) the hop order needs 25-28 sweeps to 1e-8
against 22 in the order of the hard cost-to-go ``J``, but its sweeps are about 20% cheaper (its
heads lie closer to their rows) and it needs no Dijkstra; see docs/benchmarks.md.
"""

from __future__ import annotations

import threading
import weakref
from functools import cached_property

import numpy as np
from numba import njit, prange

from hioc.errors import InvalidParameterError
from hioc.graph import Graph
from hioc.planning import fastmath as F
from hioc.planning import kernels as K

__all__ = [
    "GoalLayout",
    "forget_layouts",
    "goal_layout",
    "layout_pass",
    "remember_layout",
]  # and the forward pass's kernels

CACHED_GOALS = 4
"""Layouts kept per graph (the most recently used goals)."""

_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


class GoalLayout:
    """The nodes that reach ``goal`` in breadth-first order from it, and the CSR renumbered so.

    Attributes
    ----------
    goal : int
    order : array of int64, shape (R,)
        The R nodes that reach the goal, by hop distance to it (the goal first; within a distance,
        in the order the search from the goal discovers them). Every node comes after the successor
        it was discovered from.
    indptr : array of int64, shape (R + 1,)
        Rows of the renumbered graph (row ``i`` is node ``order[i]``; the goal's row is empty: it is
        absorbing). Only edges whose head reaches the goal are kept.
    heads : array of int32, shape (E_R,)
        Heads as ranks (positions in ``order``).
    edges : array of int, shape (E_R,)
        The original edge id of every entry (int32 where the graph has fewer than 2**31 edges).
    """

    def __init__(self, graph: Graph, goal: int) -> None:
        rev_indptr, _, rev_tails = graph.reverse
        order = np.empty(graph.n_nodes, dtype=np.int64)
        rank = np.full(graph.n_nodes, -1, dtype=np.int32)
        n_reach = bfs_order(rev_indptr, rev_tails, goal, order, rank)
        self.goal = int(goal)
        self.order = order[:n_reach].copy()
        if n_reach == graph.n_nodes:  # every head reaches the goal: every out-edge is kept
            counts = graph.out_degree[self.order]
            counts[0] = 0  # the goal's row is empty
        else:
            counts = np.empty(n_reach, dtype=np.int64)
            K.ordered_row_counts(graph.indptr, graph.heads, self.order, rank, counts)
        self.indptr = np.zeros(n_reach + 1, dtype=np.int64)
        np.cumsum(counts, out=self.indptr[1:])
        n_e = int(self.indptr[-1])
        self.heads = np.empty(n_e, dtype=np.int32)
        self.edges = np.empty(n_e, dtype=np.int32 if graph.n_edges < 2**31 else np.int64)
        layout_fill(
            graph.indptr, graph.heads, self.order, rank, self.indptr, self.heads, self.edges
        )
        for a in (self.order, self.indptr, self.heads, self.edges):
            a.flags.writeable = False

    ARRAYS = ("order", "indptr", "heads", "edges", "t_indptr", "t_tails", "t_perm")
    """Names of the arrays of :meth:`arrays` / :meth:`from_arrays` (the last three: the transpose)."""

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array of the layout, its transpose included, by the names of :data:`ARRAYS`.

        With :meth:`from_arrays` this lets a caller keep a layout on disk beside its graph (a scene
        reloaded at every evaluation of a streamed fit then skips the search and the renumbering).
        """
        own = (self.order, self.indptr, self.heads, self.edges, *self.transpose)
        return dict(zip(self.ARRAYS, own, strict=True))

    @classmethod
    def from_arrays(cls, graph: Graph, goal: int, arrays: dict[str, np.ndarray]) -> GoalLayout:
        """The layout of ``graph`` and ``goal`` from arrays that :meth:`arrays` gave for them.

        Only shapes and the goal's place are checked (O(1)): the arrays must come from
        :meth:`arrays` of the same graph and goal (memory-mapped files are fine).

        Raises
        ------
        InvalidParameterError
            Arrays missing or of shapes that cannot belong to ``graph`` and ``goal``.
        """
        missing = [name for name in cls.ARRAYS if name not in arrays]
        a = {name: arrays[name] for name in cls.ARRAYS if name in arrays}
        n_reach = a["order"].shape[0] if "order" in a else 0
        n_e = a["heads"].shape[0] if "heads" in a else -1
        if (
            missing
            or not 1 <= n_reach <= graph.n_nodes
            or int(a["order"][0]) != int(goal)
            or a["indptr"].shape != (n_reach + 1,)
            or a["t_indptr"].shape != (n_reach + 1,)
            or int(a["indptr"][-1]) != n_e
            or n_e > graph.n_edges
            or any(a[name].shape != (n_e,) for name in ("edges", "t_tails", "t_perm"))
        ):
            raise InvalidParameterError(
                f"GoalLayout.from_arrays: the arrays (missing: {missing or 'none'}) do not form "
                f"the layout of goal {goal} on a graph of {graph.n_nodes} nodes and "
                f"{graph.n_edges} edges; build it with goal_layout(graph, goal) instead."
            )
        layout = cls.__new__(cls)
        layout.goal = int(goal)
        layout.order, layout.indptr, layout.heads, layout.edges = (
            a["order"],
            a["indptr"],
            a["heads"],
            a["edges"],
        )
        layout.__dict__["transpose"] = (a["t_indptr"], a["t_tails"], a["t_perm"])
        return layout

    @cached_property
    def transpose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """In-edges of the renumbered graph: ``(indptr (R+1,), tails (E_R,), perm (E_R,))``.

        ``perm[k]`` is the position in :attr:`heads` of the transpose's k-th entry.
        """
        n = self.order.size
        t_indptr = np.zeros(n + 1, dtype=np.int64)
        t_tails = np.empty(self.heads.size, dtype=np.int32)
        t_perm = np.empty(self.heads.size, dtype=self.edges.dtype)
        K.transpose_csr(self.indptr, self.heads, n, t_indptr, t_tails, t_perm)
        for a in (t_indptr, t_tails, t_perm):
            a.flags.writeable = False
        return t_indptr, t_tails, t_perm

    @cached_property
    def hop_depth(self) -> int:
        """The largest hop distance to the goal (0 for the goal alone), from the transpose."""
        t_indptr, t_tails, _ = self.transpose
        n = self.order.size
        return int(hop_depth(t_indptr, t_tails, 0, n, n))

    @property
    def nbytes(self) -> int:
        """Memory held (the transpose included once it was asked for)."""
        arrays = [self.order, self.indptr, self.heads, self.edges]
        if "transpose" in self.__dict__:
            arrays += list(self.__dict__["transpose"])
        return sum(a.nbytes for a in arrays)


def goal_layout(graph: Graph, goal: int) -> GoalLayout:
    """The :class:`GoalLayout` of ``graph`` and ``goal``, from the cache or built now.

    The cache holds the layouts of the last :data:`CACHED_GOALS` goals of every graph and lives as
    long as the graph (a weak reference); a graph is immutable, so a layout never goes stale.
    """
    with _LOCK:
        per_graph = _CACHE.get(graph)
        if per_graph is not None and goal in per_graph:
            layout = per_graph.pop(goal)
            per_graph[goal] = layout  # most recently used last
            return layout
    layout = GoalLayout(graph, goal)
    remember_layout(graph, layout)
    return layout


def remember_layout(graph: Graph, layout: GoalLayout) -> None:
    """Put ``layout`` (of ``graph`` and ``layout.goal``, e.g. from :meth:`GoalLayout.from_arrays`)
    into the cache, as the most recently used goal of ``graph``."""
    with _LOCK:
        per_graph = _CACHE.setdefault(graph, {})
        per_graph.pop(layout.goal, None)
        per_graph[layout.goal] = layout
        while len(per_graph) > CACHED_GOALS:
            per_graph.pop(next(iter(per_graph)))


def forget_layouts(graph: Graph) -> None:
    """Drop the cached layouts of ``graph`` (the next call builds them again; for benchmarks)."""
    with _LOCK:
        _CACHE.pop(graph, None)


# ------------------------------------------------------------------------------------ kernels
@njit(cache=True)
def bfs_order(rev_indptr, rev_tails, goal, order, rank):
    """Breadth-first search from ``goal`` over the in-edges: fills ``order`` and ``rank`` (-1 where
    the goal is unreachable; ``rank`` must be -1 on entry). Returns the number of nodes found."""
    order[0] = goal
    rank[goal] = 0
    head = 0
    tail = 1
    ahead = F.PREFETCH_ROWS
    while head < tail:
        if head + ahead < tail:  # the in-edge row searched `ahead` nodes from now
            w = order[head + ahead]
            F.prefetch_span(rev_tails, rev_indptr[w], rev_indptr[w + 1])
        v = order[head]
        head += 1
        for j in range(rev_indptr[v], rev_indptr[v + 1]):
            u = rev_tails[j]
            if rank[u] < 0:
                rank[u] = tail
                order[tail] = u
                tail += 1
    return tail


@njit(cache=True)
def hop_depth(rev_indptr, rev_tails, goal, n, limit):
    """The largest hop distance to ``goal`` of a node that reaches it, by a breadth-first search
    that stops (returning ``limit + 1``) at the first node farther than ``limit``."""
    dist = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    queue[0] = goal
    dist[goal] = 0
    head = 0
    tail = 1
    while head < tail:
        v = queue[head]
        head += 1
        for j in range(rev_indptr[v], rev_indptr[v + 1]):
            u = rev_tails[j]
            if dist[u] < 0:
                dist[u] = dist[v] + 1
                if dist[u] > limit:
                    return limit + 1
                queue[tail] = u
                tail += 1
    return dist[queue[tail - 1]]


@K.threaded
def layout_fill(indptr, heads, order, rank, new_indptr, new_heads, new_edges):
    """Fill the renumbered CSR (heads as ranks, original edge ids); the goal's row stays empty.
    Rows are independent: threaded where cores are idle (:func:`hioc.planning.kernels.usable_threads`)."""
    ahead = F.PREFETCH_ROWS
    for i in prange(1, order.size):
        if i + ahead < order.size:  # rows are read in hop order, scattered over the graph
            w = order[i + ahead]
            F.prefetch_span(heads, indptr[w], indptr[w + 1])
        s = order[i]
        pos = new_indptr[i]
        for e in range(indptr[s], indptr[s + 1]):
            r = rank[heads[e]]
            if r >= 0:
                new_heads[pos] = r
                new_edges[pos] = e
                pos += 1


@njit(cache=True, inline="always")
def _prefetch_costs(indptr, edges, costs, i):
    """Prefetch the costs of row ``i`` of the renumbered graph (if any): they lie in the original
    edge order, between the row's first and last original edge ids."""
    if i < indptr.size - 1 and indptr[i] < indptr[i + 1]:
        F.prefetch_span(costs, edges[indptr[i]], edges[indptr[i + 1] - 1] + 1)


@njit(cache=True)
def layout_pass(indptr, heads, edges, costs, weights, upper):
    """One pass over the renumbered edges for new ``costs`` (E,) in the original edge order.

    Fills ``weights`` (E_R,) with ``exp(-c_e)`` and ``upper`` (R,) with the cost of one path from every
    node to the goal (a min-plus Gauss-Seidel pass in hop order, where every node's discovering
    successor comes first): ``upper >= J``. Returns ``(row_max, row_min, cost_max)``: the largest and
    smallest out-weight row sums over the edges between non-goal nodes (a largest below one
    certifies a finite partition function, see :func:`hioc.planning.divergence.row_sum_bound`) and
    the largest cost read. (The exp stays the C library's: a vectorisable one in a separate loop
    took 0.031 s instead of 0.045 s on the 4.2M-edge roadmap, but see :mod:`hioc.planning.fastmath`.)
    """
    n = indptr.size - 1
    upper[0] = 0.0
    for i in range(1, n):
        upper[i] = np.inf
    row_max = 0.0
    row_min = np.inf
    cost_max = 0.0
    for i in range(1, n):
        _prefetch_costs(indptr, edges, costs, i + F.PREFETCH_ROWS)
        m = np.inf
        acc = 0.0
        for j in range(indptr[i], indptr[i + 1]):
            c = costs[edges[j]]
            w = np.exp(-c)
            weights[j] = w
            t = heads[j]
            if t != 0:
                acc += w
            x = c + upper[t]
            if x < m:
                m = x
            if c > cost_max:
                cost_max = c
        upper[i] = m
        if acc > row_max:
            row_max = acc
        if acc < row_min:
            row_min = acc
    return row_max, row_min, cost_max


@njit(cache=True)
def relax_upper(indptr, heads, edges, costs, upper):
    """One more min-plus Gauss-Seidel pass ``upper(i) = min(upper(i), c_e + upper(t))`` in hop
    order (``upper`` stays the cost of a path, so ``>= J``); returns the largest decrease."""
    delta = 0.0
    for i in range(1, indptr.size - 1):
        _prefetch_costs(indptr, edges, costs, i + F.PREFETCH_ROWS)
        m = upper[i]
        for j in range(indptr[i], indptr[i + 1]):
            x = costs[edges[j]] + upper[heads[j]]
            if x < m:
                m = x
        if upper[i] - m > delta:
            delta = upper[i] - m
        upper[i] = m
    return delta


# ------------------------------------------------------------------- the forward pass's policy
@njit(cache=True)
def inverse_row_totals(indptr, heads, coef, y, out):
    """``out[i] = 1 / sum_{j in row i} coef_j y[heads_j]``: the soft policy's normaliser (the
    goal's row, empty, gets 0)."""
    out[0] = 0.0
    for i in range(1, indptr.size - 1):
        acc = 0.0
        for j in range(indptr[i], indptr[i + 1]):
            acc += coef[j] * y[heads[j]]
        out[i] = 1.0 / acc if acc > 0.0 else 0.0


@njit(cache=True)
def transposed_policy(t_indptr, t_tails, t_perm, coef, y, inv_totals, t_pi):
    """The soft policy ``pi_e = coef_e y(v) / total(u)`` of every edge e = (u, v) in transposed
    (in-edge) order: ``t_pi[k]`` for the transpose's k-th entry (see :attr:`GoalLayout.transpose`)."""
    ahead = 32 * F.PREFETCH_ROWS // 8  # entries ahead: coef is gathered all over the edges
    last = t_perm.size - ahead
    for v in range(t_indptr.size - 1):
        yv = y[v]
        for k in range(t_indptr[v], t_indptr[v + 1]):
            if k < last:
                F.prefetch(coef, t_perm[k + ahead])
            t_pi[k] = coef[t_perm[k]] * yv * inv_totals[t_tails[k]]


@njit(cache=True)
def scatter_flows(indptr, heads, edges, coef, y, inv_totals, occupancy, out):
    """``out[original edge] = occupancy(u) pi_e`` for every edge e = (u, v) of the renumbered graph."""
    n = indptr.size - 1
    for i in range(1, n):
        ahead = i + F.PREFETCH_ROWS  # the row's flows land in the original edge order
        if ahead < n and indptr[ahead] < indptr[ahead + 1]:
            F.prefetch_span(out, edges[indptr[ahead]], edges[indptr[ahead + 1] - 1] + 1)
        d = occupancy[i] * inv_totals[i]
        for j in range(indptr[i], indptr[i + 1]):
            out[edges[j]] = d * coef[j] * y[heads[j]]
