"""Soft cost-to-go ``V(s) = -log Z(s)``: the log partition function over paths to a goal.

``Z(s) = sum over paths s -> goal of exp(-C(path))`` (all paths, or those of at most ``horizon``
edges). ``V`` satisfies the soft Bellman equation ``V(s) = softmin_{e=(s,t)} (c_e + V(t))``,
``V(goal) = 0``, ``softmin x = -log sum exp(-x)``, lies below the hard cost-to-go ``J`` and tends to
it as the costs are scaled up. For an infinite horizon ``Z`` is finite only while the weighted
adjacency ``exp(-c)`` has spectral radius below one (see :mod:`hioc.planning.linear`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from hioc.errors import ConvergenceError, DivergenceError, InvalidParameterError
from hioc.graph import Graph
from hioc.planning import kernels as K
from hioc.planning.checks import check_costs, check_horizon, check_iteration, check_node
from hioc.planning.hard import CostToGo, cost_to_go
from hioc.planning.linear import OrderedSystem, iterate, solve_linear

__all__ = ["SoftCostToGo", "resolve_soft", "soft_cost_to_go"]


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
    system : OrderedSystem or None
        The renumbered linear system that was solved (infinite horizon, linear solve), kept for the
        forward pass and for warm starts.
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
    system: OrderedSystem | None = field(default=None, repr=False)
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
    horizon = check_horizon(horizon)
    check_iteration(tol, max_sweeps)
    if horizon is None and _usable_warm_start(warm_start, graph, goal):
        prior = warm_start.system
        ordered = prior.reweighted(c, warm_start.values[prior.order])
        # Start from below, as the cold start does: the old shortest-path tree's paths, priced at
        # the new costs, cost at least J >= V, so y0 = exp(phi - C_tree) <= y = exp(phi - V).
        # (From above, stale values of the nodes farther out would dominate every sum and the
        # error would shrink by only one edge weight per sweep.)
        with np.errstate(under="ignore"):
            y0 = np.exp(ordered.phi - prior.tree.accumulate(c)[ordered.order])
        if y0.min() > 1e-200:
            try:
                y, deltas, error = solve_linear(ordered, tol, max_sweeps, y0)
            except (DivergenceError, ConvergenceError):
                y = None  # let the cold start decide: its divergence test is the proven one
            # y = exp(phi - V) must stay well inside float range both ways; else start cold.
            if y is not None and y.min() > 1e-200:
                return _linear_result(graph, c, goal, ordered, y, deltas, error, None)
    hard = cost_to_go(graph, c, goal)
    if horizon is not None:
        return _soft_finite(graph, c, goal, horizon, hard)
    ordered = OrderedSystem.build(graph, c, hard)
    y, deltas, error = solve_linear(ordered, tol, max_sweeps)
    if y is not None:
        return _linear_result(graph, c, goal, ordered, y, deltas, error, hard)
    # The scaled partition function left float range (J - V > ~575: astronomically many near-optimal
    # paths): iterate in log space from the Dijkstra start instead.
    values = hard.values.copy()
    deltas, error = _solve_log_space(graph, c, goal, hard.order, values, tol, max_sweeps, parallel)
    return SoftCostToGo(
        values, goal, None, None, len(deltas), deltas[-1], error, hard, None, graph, c
    )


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
    ordered = warm.system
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


def _solve_log_space(graph, c, goal, order, values, tol, max_sweeps, parallel):
    """Gauss-Seidel soft Bellman sweeps in log space (in place); returns (deltas, error bound)."""
    threaded = parallel and numba.get_num_threads() > 1 and graph.n_edges >= K.PARALLEL_MIN_SIZE

    def sweep(_omega: float) -> float:
        if threaded:
            return float(K.soft_sweep_parallel(
                graph.indptr, graph.heads, c, order, goal, values, 256, numba.get_num_threads()
            ))  # fmt: skip
        return float(K.soft_sweep_serial(graph.indptr, graph.heads, c, order, goal, values))

    deltas, error, _ = iterate(sweep, tol, max_sweeps, relax=False)
    return deltas, error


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


def resolve_soft(
    graph: Graph, costs: Any, goal: int, horizon: int | None, values: SoftCostToGo | None
):
    """Return validated costs and soft values, reusing ``values`` if it matches."""
    c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    horizon = check_horizon(horizon)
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
