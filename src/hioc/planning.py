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

from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from hioc import _kernels as K
from hioc.errors import (
    ConvergenceError,
    DivergenceError,
    HiocError,
    InvalidParameterError,
    NoPathError,
)
from hioc.graph import Graph

__all__ = [
    "CostToGo",
    "SoftCostToGo",
    "check_costs",
    "check_node",
    "cost_to_go",
    "expected_edge_visits",
    "most_likely_path",
    "path_log_probability",
    "reversed_adjacency",
    "sample_paths",
    "soft_cost_to_go",
    "soft_policy",
]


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


def check_node(
    graph: Graph, node: Any, name: str, error: type[HiocError] = InvalidParameterError
) -> int:
    """Validate a node id of ``graph`` and return it as int.

    ``error`` is the class raised (e.g. InvalidDemonstrationError where the node comes from data).
    """
    if isinstance(node, bool) or not isinstance(node, (int, np.integer)):
        raise error(f"{name} must be an int node id; got {node!r}.")
    if not 0 <= node < graph.n_nodes:
        raise error(f"{name} node {node} is not a node of the graph (ids 0..{graph.n_nodes - 1}).")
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


def reversed_adjacency(graph: Graph, costs: np.ndarray) -> sp.csr_matrix:
    """The reversed graph as a scipy CSR matrix with ``costs`` (E,) as weights, for csgraph searches.

    Row ``v`` holds the in-edges of ``v``, so a search from the goal on it gives costs *to* the goal.
    Explicit zeros stay edges (scipy treats stored zeros in CSR input as zero-cost edges).
    """
    rev_indptr, rev_edges, rev_tails = graph.reverse
    return sp.csr_matrix((costs[rev_edges], rev_tails, rev_indptr), shape=(graph.n_nodes,) * 2)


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
    values, pred = dijkstra(
        reversed_adjacency(graph, c), directed=True, indices=goal, return_predecessors=True
    )
    reach = np.isfinite(values)
    next_node = np.where(reach, pred, -1).astype(np.int64)
    next_node[goal] = -1
    has_next = next_node >= 0
    next_edge = np.full(graph.n_nodes, -1, dtype=np.int64)
    nodes = np.flatnonzero(has_next)
    next_edge[nodes] = graph.edge_ids(nodes, next_node[nodes])
    depth = _tree_depth(next_node, reach)
    reachable = np.flatnonzero(reach)
    # By (J, depth): a successor has J no larger and depth one less, so it always comes first, even
    # across zero-cost ties; the goal (J = 0, depth 0) is first.
    order = reachable[np.lexsort((depth[reachable], values[reachable]))]
    return CostToGo(
        values, next_node, next_edge, order.astype(np.int64), depth, goal, graph.n_edges
    )


def _tree_depth(next_node: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Edges from every node to the goal along the tree (-1 where unreachable), by pointer jumping.

    Every round doubles how far each node's ancestor pointer reaches, so ``O(N log depth)`` work
    instead of ``O(N depth)`` for a level-by-level pass (road networks have trees 1,000 deep).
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


# ---------------------------------------------------------------------------------------- soft values
@dataclass(frozen=True, eq=False)
class SoftCostToGo:
    """The soft cost-to-go ``V(s) = -log Z(s)`` to one goal, with how it was reached.

    Attributes
    ----------
    values : array of float, shape (N,)
        ``V`` for the full horizon (``inf`` where the goal is unreachable within it).
    goal : int
    horizon : int or None
        The path-length bound, or None for all paths.
    by_horizon : array of float, shape (horizon + 1, N), or None
        ``V_h`` for every remaining budget ``h = 0..horizon`` (finite horizon only); the forward pass
        and the sampler need them.
    sweeps : int
        Bellman sweeps performed.
    residual : float
        Largest change in the last sweep (infinite horizon; 0 for a finite horizon, which is exact).
    error_bound : float
        Estimated max distance of ``V`` to the fixed point: ``residual * r / (1 - r)`` with ``r`` the
        observed contraction rate of the last sweeps; below the requested ``tol`` on return (infinite
        horizon, cold or warm start). 0 for a finite horizon, which is computed exactly.
    hard : CostToGo or None
        The Dijkstra solution used as the start; None when warm-started from earlier soft values.
    graph : Graph
        The graph solved on; ``costs`` (E,) the costs solved for. Functions that accept precomputed
        ``values=`` check both, so values are never reused for another graph or other costs.
    """

    values: np.ndarray
    goal: int
    horizon: int | None
    by_horizon: np.ndarray | None
    sweeps: int
    residual: float
    error_bound: float
    hard: CostToGo | None
    _ordered: _Ordered | None = field(default=None, repr=False)
    graph: Graph | None = field(default=None, repr=False)
    costs: np.ndarray | None = field(default=None, repr=False)

    def at(self, remaining: int) -> np.ndarray:
        """``V_h`` for ``remaining`` steps left (the full values for an infinite horizon)."""
        if self.by_horizon is None:
            return self.values
        if (
            isinstance(remaining, bool)
            or not isinstance(remaining, (int, np.integer))
            or not (0 <= remaining <= self.horizon)
        ):
            raise InvalidParameterError(
                f"remaining must be an int in 0..{self.horizon} (the horizon); got {remaining!r}."
            )
        return self.by_horizon[remaining]


def _check_horizon(horizon: Any) -> int | None:
    if horizon is None:
        return None
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise InvalidParameterError(
            f"horizon must be a positive int (the most edges a path may have) or None for no bound; "
            f"got {horizon!r}."
        )
    return int(horizon)


def soft_cost_to_go(
    graph: Graph,
    costs: Any,
    goal: int,
    horizon: int | None = None,
    *,
    tol: float = 1e-8,
    max_sweeps: int = 10_000,
    parallel: bool = True,
    warm_start: SoftCostToGo | None = None,
) -> SoftCostToGo:
    """Soft cost-to-go ``V(s) = -log sum_{paths s -> goal} exp(-C(path))``.

    Solves the soft Bellman equation ``V(s) = softmin_{e=(s,t)} (c_e + V(t))``, ``V(goal) = 0``, in log
    space (Ziebart et al. 2008, Algorithm 1 in log form; paper 002 Eq. 4).

    * ``horizon=None``: warm-started from the Dijkstra cost-to-go ``J >= V``. Writing
      ``Z(s) = exp(-J(s)) y(s)`` turns the equation into the linear system
      ``y(s) = sum_e exp(J(s) - c_e - J(t)) y(t)``, ``y(goal) = 1``, whose coefficients lie in (0, 1]
      (no overflow, one ``exp`` per edge in all). It is solved by Gauss-Seidel sweeps over the nodes
      renumbered by increasing ``J`` (downhill information crosses the graph in one sweep; memory is
      read in order), over-relaxed once the observed contraction rate allows. Stops when the
      estimated distance to the fixed point is below ``tol``. If the partition function is infinite
      the sweeps stop contracting and :class:`hioc.DivergenceError` is raised. Where ``J - V``
      exceeds the float range, log-space soft Bellman sweeps take over (``parallel`` threads).
    * ``horizon=T``: exactly ``T`` synchronous sweeps from ``V_0 = 0`` at the goal, ``inf`` elsewhere,
      counting paths of at most ``T`` edges. Always finite; no tolerance involved.

    Parameters
    ----------
    graph : Graph
    costs : array of float, shape (E,)
        Non-negative edge costs.
    goal : int
    horizon : int or None
    tol : float
        Target max error of ``V`` (infinite horizon).
    max_sweeps : int
        Sweep budget (infinite horizon); :class:`hioc.ConvergenceError` past it.
    parallel : bool
        Allow the threaded log-space sweep (used only in the float-range fallback, on large graphs).
        The other passes pick their threaded or serial build by input size.
    warm_start : SoftCostToGo, optional
        Soft values of the same Graph object and goal under other costs (infinite horizon), for
        example the previous step of a fit. They replace the Dijkstra start: the renumbered graph is
        reused, the earlier values serve as the potential, and the sweeps start from below (the old
        shortest-path tree's paths priced at the new costs), so neither a shortest-path search nor a
        renumbering is needed; the number of sweeps is about the same. The result is the same fixed
        point; ``hard`` is then None. If the warm solve fails to converge it falls back to the cold
        start, whose divergence test decides.

    Returns
    -------
    SoftCostToGo
    """
    c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    horizon = _check_horizon(horizon)
    _check_iteration(tol, max_sweeps)
    if horizon is None and _usable_warm_start(warm_start, graph, goal):
        prior = warm_start._ordered
        ordered = prior.reweighted(c, warm_start.values[prior.order])
        # Start from below, as the cold start does: the old shortest-path tree's paths, priced at
        # the new costs, cost at least J >= V, so y0 = exp(phi - C_tree) <= y = exp(phi - V).
        # (From above, stale values of the nodes farther out would dominate every sum and the
        # error would shrink by only one edge weight per sweep.)
        with np.errstate(under="ignore"):
            y0 = np.exp(ordered.phi - prior.tree.accumulate(c)[ordered.order])
        if y0.min() > 1e-200:
            try:
                y, deltas, error = _solve_linear(ordered, tol, max_sweeps, y0)
            except (DivergenceError, ConvergenceError):
                y = None  # let the cold start decide: its divergence test is the proven one
            # y = exp(phi - V) must stay well inside float range both ways; else start cold.
            if y is not None and y.min() > 1e-200:
                return _linear_result(graph, c, goal, ordered, y, deltas, error, None)
    hard = cost_to_go(graph, c, goal)
    if horizon is not None:
        return _soft_finite(graph, c, goal, horizon, hard)
    ordered = _Ordered.build(graph, c, hard)
    y, deltas, error = _solve_linear(ordered, tol, max_sweeps)
    if y is not None:
        return _linear_result(graph, c, goal, ordered, y, deltas, error, hard)
    # The scaled partition function left float range (J - V > ~575: astronomically many near-optimal
    # paths): iterate in log space from the Dijkstra start instead.
    values = hard.values.copy()
    deltas, error = _solve_log_space(graph, c, goal, hard.order, values, tol, max_sweeps, parallel)
    return SoftCostToGo(
        values, goal, None, None, len(deltas), deltas[-1], error, hard, None, graph, c
    )


def _check_iteration(tol: Any, max_sweeps: Any) -> None:
    if isinstance(tol, bool) or not isinstance(tol, (float, int, np.floating)) or not tol > 0:
        raise InvalidParameterError(f"tol must be a positive float; got {tol!r}.")
    if (
        isinstance(max_sweeps, bool)
        or not isinstance(max_sweeps, (int, np.integer))
        or max_sweeps < 1
    ):
        raise InvalidParameterError(f"max_sweeps must be a positive int; got {max_sweeps!r}.")


def _usable_warm_start(warm: SoftCostToGo | None, graph: Graph, goal: int) -> bool:
    if warm is None:
        return False
    if not isinstance(warm, SoftCostToGo):
        raise InvalidParameterError(
            f"warm_start must be a SoftCostToGo; got {type(warm).__name__}."
        )
    if warm.graph is not graph:
        raise InvalidParameterError(
            "warm_start holds soft values of another graph; warm-start only from an earlier "
            "soft_cost_to_go of this same Graph object."
        )
    ordered = warm._ordered
    return (
        warm.goal == goal
        and warm.horizon is None
        and ordered is not None
        and ordered.y is not None
        and warm.values.size == graph.n_nodes
        and ordered.edges.size <= graph.n_edges
    )


def _linear_result(graph, costs, goal, ordered, y, deltas, error, hard) -> SoftCostToGo:
    values = np.full(graph.n_nodes, np.inf)
    values[ordered.order] = ordered.phi - np.log(y)
    ordered.y = y
    return SoftCostToGo(
        values, goal, None, None, len(deltas), deltas[-1], error, hard, ordered, graph, costs
    )


@dataclass(eq=False)
class _Ordered:
    """The graph renumbered by a potential, restricted to the R nodes that reach the goal.

    ``order`` (R,) the original ids by increasing potential (the goal first), ``indptr`` (R+1,),
    ``heads`` (E_R,) as ranks, ``edges`` (E_R,) the original edge ids, ``phi`` (R,) the potential
    (J for a cold start, earlier soft values for a warm one), ``coef`` (E_R,) the scaled weights
    ``a_e = exp(phi(s) - c_e - phi(t))``; ``y`` (R,) = ``exp(phi - V)`` once solved.
    """

    order: np.ndarray
    indptr: np.ndarray
    heads: np.ndarray
    edges: np.ndarray
    phi: np.ndarray
    coef: np.ndarray
    y: np.ndarray | None = None
    omega: float | None = None
    tree: CostToGo | None = field(default=None, repr=False)
    _transpose: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def transpose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """In-edges of the renumbered graph: ``(indptr (R+1,), tails (E_R,), perm (E_R,))``."""
        if self._transpose is None:
            n = self.order.size
            t_indptr = np.zeros(n + 1, dtype=np.int64)
            t_tails = np.empty(self.heads.size, dtype=np.int32)
            t_perm = np.empty(self.heads.size, dtype=np.int64)
            K.transpose_csr(self.indptr, self.heads, n, t_indptr, t_tails, t_perm)
            self._transpose = (t_indptr, t_tails, t_perm)
        return self._transpose

    @classmethod
    def build(cls, graph: Graph, costs: np.ndarray, hard: CostToGo) -> _Ordered:
        """Renumber by J (Dijkstra's order) and compute the coefficients."""
        order = hard.order
        rank = np.full(graph.n_nodes, -1, dtype=np.int32)
        rank[order] = np.arange(order.size, dtype=np.int32)
        if order.size == graph.n_nodes:  # everything reaches the goal: keep every edge
            counts = graph.out_degree[order].copy()
            counts[0] = 0  # the goal is absorbing
        else:
            counts = np.empty(order.size, dtype=np.int64)
            K.ordered_row_counts(graph.indptr, graph.heads, order, rank, counts)
        indptr = np.zeros(order.size + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        n_e = int(indptr[-1])
        heads = np.empty(n_e, dtype=np.int32)
        edges = np.empty(n_e, dtype=np.int64)
        coef = np.empty(n_e)
        K.ordered_fill(
            graph.indptr, graph.heads, costs, order, rank, hard.values, indptr, heads, edges, coef
        )
        return cls(order, indptr, heads, edges, hard.values[order], coef, tree=hard)

    def reweighted(self, costs: np.ndarray, phi: np.ndarray) -> _Ordered:
        """The same renumbered structure with new costs and potential ``phi`` (R,), in rank order."""
        coef = np.empty_like(self.coef)
        K.ordered_coef(self.indptr, self.heads, self.edges, costs, phi, coef)
        return _Ordered(
            self.order, self.indptr, self.heads, self.edges, phi, coef,
            omega=self.omega, tree=self.tree, _transpose=self._transpose,
        )  # fmt: skip


_OVERFLOW = 1e250  # y = exp(J - V) beyond this hands over to the log-space iteration


def _solve_linear(ordered: _Ordered, tol: float, max_sweeps: int, y0: np.ndarray | None = None):
    """Solve the scaled system for ``y`` from ``y0`` (default: ones, the Dijkstra start).

    Returns (y or None on overflow, deltas, error bound).
    """
    y = np.ones(ordered.order.size) if y0 is None else y0
    rhs = np.zeros_like(y)
    rhs[0] = 1.0  # the goal's row has no entries: y(goal) = 1
    deltas, error, ordered.omega = _sor(
        ordered.indptr, ordered.heads, ordered.coef, rhs, y, tol, max_sweeps,
        backwards=False, relative=True, overflow=_OVERFLOW,
    )  # fmt: skip
    return (None if error is None else y), deltas, error


def _sor(indptr, cols, coef, rhs, x, tol, max_sweeps, *, backwards, relative, overflow=np.inf,
         omega: float | None = None):  # fmt: skip
    """SOR sweeps on ``x = rhs + C x`` in place until the estimated error is below ``tol``.

    See :func:`_iterate`; returns ``(deltas, error, omega)`` with ``error = None`` when ``x`` passed
    ``overflow``.
    """

    def sweep(w: float) -> float:
        return float(K.sor_sweep(indptr, cols, coef, rhs, x, w, backwards, relative))

    return _iterate(sweep, tol, max_sweeps, omega=omega, relax=True,
                    out_of_range=lambda: x.max(initial=0.0) > overflow)  # fmt: skip


def _iterate(sweep, tol, max_sweeps, *, omega=None, relax=True, out_of_range=None):
    """Run ``sweep(omega) -> largest change`` until the estimated error is below ``tol``.

    With ``relax``, the first sweeps are plain Gauss-Seidel (omega = 1, convergent whenever the
    spectral radius is below one); from their contraction rate r the relaxation moves halfway to the
    classical optimum 2 / (1 + sqrt(1 - r)), and if the changes then grow three sweeps running it
    drops back to 1 for good. A known good ``omega`` (the backward solve's, for the forward pass on
    the same graph) skips the warm-up. The error bound is ``delta * r / (1 - r)``, r the last
    contraction. Returns ``(deltas, error, omega)``; ``error`` is None when ``out_of_range()`` says the
    iterate left float range. Raises DivergenceError / ConvergenceError (see :func:`_check_progress`).
    """
    deltas: list[float] = []
    recent: list[float] = []  # the changes since omega last changed: the rates are read off these
    relaxed = omega is not None or not relax
    omega = 1.0 if omega is None else float(omega)
    for sweep_no in range(1, max_sweeps + 1):
        delta = sweep(omega)
        deltas.append(delta)
        recent.append(delta)
        if not np.isfinite(delta) or (out_of_range is not None and out_of_range()):
            if out_of_range is None:
                _raise_divergence(sweep_no, deltas)
            # Out of float range: whether Z is infinite or only astronomically large, the caller's
            # log-space iteration finds out.
            return deltas, None, omega
        if delta == 0.0:
            return deltas, 0.0, omega
        if omega > 1.0 and len(recent) >= 3 and recent[-1] > recent[-2] > recent[-3]:
            omega, recent = 1.0, []  # over-relaxation is unstable here: plain sweeps from now on
            continue
        if len(recent) == 5 and not relaxed:
            r = _rate(recent, 3)
            if r < 1.0:
                omega, relaxed = 1.0 + 0.5 * (2.0 / (1.0 + np.sqrt(1.0 - r)) - 1.0), True
        rate = _rate(recent, 1)
        if rate < 1.0:
            error = delta * rate / (1.0 - rate)
            if error <= tol and delta <= tol:
                return deltas, float(error), omega
        _check_progress(len(recent), recent, tol, max_sweeps - (sweep_no - len(recent)))
    _raise_stalled(tol, max_sweeps, deltas)


def _rate(deltas: list[float], window: int) -> float:
    """Geometric mean contraction of the changes over the last ``window`` sweeps (1.0 if unknown)."""
    if len(deltas) <= window or deltas[-1 - window] <= 0:
        return 1.0
    return (deltas[-1] / deltas[-1 - window]) ** (1.0 / window)


def _check_progress(sweep: int, deltas: list[float], tol: float, max_sweeps: int) -> None:
    """Raise DivergenceError when the sweeps show that Z is infinite, or too close to it to reach tol."""
    if sweep < 20:
        return
    # Contraction over the last 10 sweeps. At or above 1 the values fall without bound; just below 1
    # the sweep budget cannot reach tol: both mean Z is infinite or nearly so.
    rate10 = _rate(deltas, 10)
    if rate10 >= 1.0:
        _raise_divergence(sweep, deltas)
    if (
        rate10 > 0.0
        and np.log(tol * (1 - rate10) / deltas[-1]) / np.log(rate10) > max_sweeps - sweep
    ):
        _raise_divergence(sweep, deltas, rate10)


def _raise_stalled(tol: float, max_sweeps: int, deltas: list[float]) -> None:
    raise ConvergenceError(
        f"soft values did not reach tol={tol:g} in {max_sweeps} sweeps (last change "
        f"{deltas[-1]:.3g}); the partition function is close to diverging. Raise the costs, pass a "
        "horizon, or raise max_sweeps."
    )


def _solve_log_space(graph, c, goal, order, values, tol, max_sweeps, parallel):
    """Gauss-Seidel soft Bellman sweeps in log space (in place); returns (deltas, error bound)."""
    threaded = parallel and numba.get_num_threads() > 1 and graph.n_edges >= K.PARALLEL_MIN_SIZE

    def sweep(_omega: float) -> float:
        if threaded:
            return float(K.soft_sweep_parallel(
                graph.indptr, graph.heads, c, order, goal, values, 256, numba.get_num_threads()
            ))  # fmt: skip
        return float(K.soft_sweep_serial(graph.indptr, graph.heads, c, order, goal, values))

    deltas, error, _ = _iterate(sweep, tol, max_sweeps, relax=False)
    return deltas, error


def _raise_divergence(sweep: int, deltas: list[float], rate: float | None = None) -> None:
    how = (
        "still fall"
        if rate is None
        else f"converge too slowly to reach tol within max_sweeps (contraction rate {rate:.6f})"
    )
    raise DivergenceError(
        f"the MaxEnt partition function diverges for these costs: after {sweep} soft Bellman sweeps "
        f"the soft values {how}, changing by {deltas[-1]:.3g} per sweep, so the weighted adjacency "
        "exp(-cost) has spectral radius >= 1 or very close to it (paths that loop keep adding "
        "probability). Raise the costs (larger weights or a larger constant feature) or pass "
        "horizon=T to bound the path length."
    )


def _soft_finite(
    graph: Graph, c: np.ndarray, goal: int, horizon: int, hard: CostToGo
) -> SoftCostToGo:
    by_h = np.empty((horizon + 1, graph.n_nodes))
    by_h[0] = np.inf
    by_h[0, goal] = 0.0
    for h in range(1, horizon + 1):
        K.soft_sweep_jacobi(graph.indptr, graph.heads, c, goal, by_h[h - 1], by_h[h])
    return SoftCostToGo(
        by_h[horizon].copy(), goal, horizon, by_h, horizon, 0.0, 0.0, hard, None, graph, c
    )


def _soft(graph: Graph, costs: Any, goal: int, horizon: int | None, values: SoftCostToGo | None):
    """Return validated costs and soft values, reusing ``values`` if it matches."""
    c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    horizon = _check_horizon(horizon)
    if values is None:
        return c, soft_cost_to_go(graph, c, goal, horizon)
    if horizon is None and isinstance(values, SoftCostToGo):
        horizon = values.horizon  # the precomputed values say which distribution is meant
    if isinstance(values, SoftCostToGo) and (
        values.graph is not graph or not np.array_equal(values.costs, c)
    ):
        raise InvalidParameterError(
            "values were computed for "
            + ("another graph" if values.graph is not graph else "other costs")
            + "; pass the SoftCostToGo of this graph and these costs, or leave values=None."
        )
    if not isinstance(values, SoftCostToGo) or values.goal != goal or values.horizon != horizon:
        raise InvalidParameterError(
            "values must be the SoftCostToGo of the same goal and horizon "
            f"(goal={goal}, horizon={horizon}); got one for goal={getattr(values, 'goal', None)}, "
            f"horizon={getattr(values, 'horizon', None)}."
        )
    return c, values


def soft_policy(
    graph: Graph,
    costs: Any,
    goal: int,
    horizon: int | None = None,
    *,
    remaining: int | None = None,
    values: SoftCostToGo | None = None,
) -> np.ndarray:
    """Probability of every edge given its tail under the MaxEnt path distribution, shape (E,).

    ``pi(e = (s, t) | s) = exp(V(s) - c_e - V(t))``, computed as ``exp(-(c_e + V(t)))`` normalised over
    the out-edges of ``s`` (equal at the fixed point, and exactly stochastic where ``V`` is converged
    only to a tolerance). With a horizon, the policy depends on the steps
    left: ``remaining`` (default: the full horizon) uses ``V_remaining`` and ``V_{remaining - 1}``.
    Rows of the goal and of nodes that cannot reach it are zero; every other row sums to one.
    """
    c, soft = _soft(graph, costs, goal, horizon, values)
    if soft.horizon is None and remaining is not None:
        raise InvalidParameterError(
            f"remaining={remaining!r} needs a finite horizon; the infinite-horizon policy does not "
            "depend on the steps left. Pass horizon=T or leave remaining=None."
        )
    if soft.horizon is None:
        v_head = soft.values
    else:
        h = soft.horizon if remaining is None else int(remaining)
        if not 1 <= h <= soft.horizon:
            raise InvalidParameterError(
                f"remaining must be in 1..{soft.horizon}; got {remaining!r}."
            )
        v_head = soft.by_horizon[h - 1]
    out = np.empty(graph.n_edges)
    K.edge_policy(graph.indptr, graph.heads, c, soft.goal, v_head, out)
    return out


# -------------------------------------------------------------------------------------- visitation
def _start_mass(graph: Graph, start: Any) -> np.ndarray:
    if isinstance(start, (int, np.integer)) and not isinstance(start, bool):
        p0 = np.zeros(graph.n_nodes)
        p0[check_node(graph, start, "start")] = 1.0
        return p0
    p0 = np.asarray(start, dtype=np.float64)
    if (
        p0.shape != (graph.n_nodes,)
        or not np.all(np.isfinite(p0))
        or np.any(p0 < 0)
        or p0.sum() <= 0
    ):
        raise InvalidParameterError(
            "start must be a node id or a start distribution: a finite, non-negative (N,) array with "
            f"positive total, N={graph.n_nodes}; got "
            + (f"shape {p0.shape}." if p0.shape != (graph.n_nodes,) else "invalid entries.")
        )
    return p0


def _check_reachable(soft: SoftCostToGo, p0: np.ndarray) -> None:
    v = soft.values
    bad = np.flatnonzero((p0 > 0) & ~np.isfinite(v))
    if bad.size:
        within = "" if soft.horizon is None else f" within {soft.horizon} edges"
        raise NoPathError(
            f"the goal {soft.goal} cannot be reached{within} from start node {int(bad[0])}; choose a "
            "start connected to the goal"
            + ("" if soft.horizon is None else " or a longer horizon")
            + "."
        )


def expected_edge_visits(
    graph: Graph,
    costs: Any,
    start: Any,
    goal: int,
    horizon: int | None = None,
    *,
    values: SoftCostToGo | None = None,
    tol: float = 1e-10,
    max_sweeps: int = 10_000,
) -> np.ndarray:
    """Expected number of traversals of every edge under the MaxEnt path distribution, shape (E,).

    ``start`` is a node or a start mass (N,) (e.g. the number of demonstrations starting at every
    node; the result is linear in it). The occupancy ``D`` solves ``D(v) = p0(v) + sum_{e=(u,v),
    u != goal} D(u) pi_e``; the visits of ``e = (u, v)`` are ``D(u) pi_e`` (Ziebart et al. 2008's
    forward pass). Infinite horizon: push sweeps over the nodes in decreasing ``J`` (mass
    that flows towards the goal moves on in the same sweep) until all but ``tol`` of the start mass
    is absorbed at the goal. Finite horizon: exactly ``horizon`` steps of the time-varying policy.

    Pass ``values`` (the :func:`soft_cost_to_go` result for the same goal and horizon) to skip
    recomputing it.
    """
    c, soft = _soft(graph, costs, goal, horizon, values)
    _check_iteration(tol, max_sweeps)
    p0 = _start_mass(graph, start)
    _check_reachable(soft, p0)
    mass = p0.sum()
    rev_indptr, rev_edges, rev_tails = graph.reverse
    if soft.horizon is not None:
        occ = p0.copy()
        occ[soft.goal] = 0.0
        nxt = np.empty_like(occ)
        visits = np.zeros(graph.n_edges)
        for h in range(soft.horizon, 0, -1):
            K.visit_step(
                rev_indptr, rev_edges, rev_tails, c, soft.goal,
                soft.by_horizon[h], soft.by_horizon[h - 1], occ, nxt, visits,
            )  # fmt: skip
            nxt[soft.goal] = 0.0
            occ, nxt = nxt, occ
        return visits
    if soft._ordered is not None and soft._ordered.y is not None:
        return _visits_ordered(graph, soft._ordered, p0, tol, max_sweeps)
    pi = np.empty(graph.n_edges)
    K.edge_policy(graph.indptr, graph.heads, c, soft.goal, soft.values, pi)
    rev_pi = pi[rev_edges]
    order = soft.hard.order[::-1].copy()
    occ = np.zeros(graph.n_nodes)
    deltas: list[float] = []
    for _ in range(max_sweeps):
        delta = K.visit_sweep(rev_indptr, rev_pi, rev_tails, p0, order, occ)
        deltas.append(delta)
        absorbed = occ[soft.goal]
        rate = _rate(deltas, 1)
        # Settled: the last change is small, and so is the geometric tail still to come.
        settled = delta <= tol * mass and (rate >= 1.0 or delta * rate / (1.0 - rate) <= tol * mass)
        if settled and abs(absorbed - mass) <= tol * mass:
            return occ[graph.tails] * pi
    _raise_visits_stalled(max_sweeps, mass - occ[soft.goal], mass)


def _visits_ordered(graph: Graph, ordered: _Ordered, p0: np.ndarray, tol: float, max_sweeps: int):
    """Forward pass on the renumbered graph: SOR sweeps on ``D = p0 + P^T D``, farthest node first.

    The policy ``P`` is transposed once (in-edges of every node), so each sweep pulls mass from the
    predecessors; in decreasing J order, mass that flows towards the goal moves on in the same sweep.
    """
    pi = np.empty_like(ordered.coef)
    K.ordered_policy(ordered.indptr, ordered.heads, ordered.coef, ordered.y, pi)
    t_indptr, t_tails, t_perm = ordered.transpose
    t_pi = pi[t_perm]
    rhs = p0[ordered.order]
    mass = rhs.sum()
    # The backward solve's relaxation usually suits the forward system too; if it does not, plain
    # Gauss-Seidel always converges here (the policy is absorbing at the goal).
    for omega in dict.fromkeys([ordered.omega or 1.0, 1.0]):
        occupancy = rhs.copy()
        try:
            _sor(t_indptr, t_tails, t_pi, rhs, occupancy, tol * mass, max_sweeps,
                 backwards=True, relative=False, omega=omega)  # fmt: skip
            break
        except (DivergenceError, ConvergenceError):
            continue
    else:
        _raise_visits_stalled(max_sweeps, abs(mass - occupancy[0]), mass)
    out = np.zeros(graph.n_edges)
    K.scatter_visits(ordered.indptr, ordered.edges, pi, occupancy, out)
    return out


def _raise_visits_stalled(max_sweeps: int, left: float, mass: float) -> None:
    raise ConvergenceError(
        f"expected visits did not settle in {max_sweeps} passes ({left:.3g} of the start mass "
        f"{mass:.6g} not yet absorbed at the goal); the paths loop a lot: raise the costs or pass a "
        "horizon."
    )


# ------------------------------------------------------------------------------- paths and sampling
def sample_paths(
    graph: Graph,
    costs: Any,
    start: int,
    goal: int,
    n: int,
    rng: np.random.Generator,
    horizon: int | None = None,
    *,
    values: SoftCostToGo | None = None,
    max_length: int | None = None,
) -> list[np.ndarray]:
    """Draw ``n`` independent paths from the MaxEnt path distribution (exact, by its soft policy).

    Returns a list of node arrays, each from ``start`` to ``goal``. With an infinite horizon a walk
    longer than ``max_length`` (default ``100 * N``) raises :class:`hioc.ConvergenceError`.
    """
    c, soft = _soft(graph, costs, goal, horizon, values)
    start = check_node(graph, start, "start")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InvalidParameterError(f"n must be a positive int; got {n!r}.")
    if not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)); got {rng!r}."
        )
    p0 = np.zeros(graph.n_nodes)
    p0[start] = 1.0
    _check_reachable(soft, p0)
    if max_length is not None and (
        isinstance(max_length, bool)
        or not isinstance(max_length, (int, np.integer))
        or max_length < 1
    ):
        raise InvalidParameterError(
            f"max_length must be a positive int or None; got {max_length!r}."
        )
    limit = soft.horizon if soft.horizon is not None else (max_length or 100 * graph.n_nodes)
    trails = [[start] for _ in range(n)]
    if start == soft.goal:
        return [np.asarray(t, dtype=np.int64) for t in trails]
    active = np.arange(n)
    nodes = np.full(n, start, dtype=np.int64)
    chosen = np.empty(n, dtype=np.int64)
    for step in range(limit):
        v_head = soft.values if soft.horizon is None else soft.by_horizon[soft.horizon - step - 1]
        u = rng.random(active.size)
        K.sample_step(graph.indptr, graph.heads, c, v_head, nodes, u, chosen[: active.size])
        nxt = graph.heads[chosen[: active.size]].astype(np.int64)
        for i, walker in enumerate(active):
            trails[walker].append(int(nxt[i]))
        keep = nxt != soft.goal
        active, nodes = active[keep], nxt[keep]
        if active.size == 0:
            break
    else:
        raise ConvergenceError(
            f"{active.size} sampled walks had not reached the goal after {limit} steps; raise "
            "max_length or the costs, or pass a horizon."
        )
    return [np.asarray(t, dtype=np.int64) for t in trails]


def most_likely_path(
    graph: Graph, costs: Any, start: int, goal: int, horizon: int | None = None
) -> np.ndarray:
    """The single most probable path: the cheapest one (of at most ``horizon`` edges if given).

    Under ``P(path) ~ exp(-C(path))`` the mode is the minimum-cost path: Dijkstra for an infinite
    horizon, ``horizon`` min-plus (Bellman-Ford) sweeps otherwise. Returns its nodes.
    """
    c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    start = check_node(graph, start, "start")
    horizon = _check_horizon(horizon)
    if horizon is None:
        return cost_to_go(graph, c, goal).path(start)
    cur = np.full(graph.n_nodes, np.inf)
    cur[goal] = 0.0
    choices = np.empty((horizon + 1, graph.n_nodes), dtype=np.int64)
    nxt = np.empty_like(cur)
    for h in range(1, horizon + 1):
        K.hard_sweep_jacobi(graph.indptr, graph.heads, c, goal, cur, nxt, choices[h])
        cur, nxt = nxt, cur
    if not np.isfinite(cur[start]):
        raise NoPathError(
            f"the goal {goal} cannot be reached from node {start} within {horizon} edges; choose a "
            "longer horizon."
        )
    nodes = [start]
    h = horizon
    while nodes[-1] != goal:
        nodes.append(int(graph.heads[choices[h, nodes[-1]]]))
        h -= 1
    return np.asarray(nodes, dtype=np.int64)


def path_log_probability(
    graph: Graph,
    costs: Any,
    nodes: Any,
    horizon: int | None = None,
    *,
    values: SoftCostToGo | None = None,
) -> float:
    """Log-probability ``-C(path) + V(start)`` of a path under the MaxEnt distribution to its last node.

    The path must be a valid path of ``graph`` that reaches its goal (last node) only at its end
    (:class:`hioc.InvalidDemonstrationError` otherwise). A path longer than ``horizon`` has
    probability zero: returns ``-inf``.
    """
    from hioc.graph import Demonstration  # local: a Demonstration validates the path

    demo = Demonstration(graph, np.asarray(nodes))
    c, soft = _soft(graph, costs, demo.goal, horizon, values)
    if soft.horizon is not None and demo.edges.size > soft.horizon:
        return -np.inf
    return float(-c[demo.edges].sum() + soft.values[demo.start])
