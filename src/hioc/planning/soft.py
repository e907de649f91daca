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

from hioc._graph_arrays import is_frozen
from hioc._progress import progress
from hioc._validation import check_memory
from hioc.errors import ConvergenceError, InvalidParameterError
from hioc.graph import Graph
from hioc.planning import kernels as K
from hioc.planning.checks import (
    SOFT_MAX_COST,
    check_cost_scale,
    check_costs,
    check_horizon,
    check_iteration,
    check_node,
)
from hioc.planning.divergence import unit_bounds
from hioc.planning.hard import CostToGo, cost_to_go
from hioc.planning.judge import Judge
from hioc.planning.layout import goal_layout, hop_depth, layout_pass, relax_upper
from hioc.planning.linear import OVERFLOW, OrderedSystem, Sweeps, iterate, solve_linear

__all__ = ["SoftCostToGo", "dijkstra_start", "resolve_soft", "soft_cost_to_go", "step_blocks"]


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
        The Dijkstra solution used as the start where the solver fell back to it (values beyond
        the float range of the hop-order solve); None otherwise.
    system : OrderedSystem or None
        The renumbered linear system that was solved (infinite horizon, linear solve), kept for the
        forward pass and for warm starts; its ``layout`` is the goal's cached hop-order layout.
    graph : Graph
        The graph solved on; ``costs`` (E,) the costs solved for. Functions that accept precomputed
        ``values=`` check both, so values are never reused for another graph or other costs.
    linear_weights : array of float, shape (E,), or None
        ``exp(-costs)`` where a finite horizon was solved in linear form (every ``Z_h = exp(-V_h)``
        a normal float); the forward pass then runs in linear form too.
    linear_z : array of float, shape (horizon + 1, N), or None
        The ``Z_h = exp(-V_h)`` rows of the linear form where they are small enough to keep
        (:data:`hioc.planning.kernels.KEEP_Z_BYTES`): the forward pass then takes no ``exp``.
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
    linear_weights: np.ndarray | None = field(default=None, repr=False)
    linear_z: np.ndarray | None = field(default=None, repr=False)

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

    * ``horizon=None``: with a potential ``phi``, ``Z(s) = exp(-phi(s)) y(s)`` turns the equation
      into the linear system ``y(s) = sum_e exp(phi(s) - c_e - phi(t)) y(t)``, ``y(goal) = 1`` (one
      ``exp`` per edge in all). It is solved by Gauss-Seidel sweeps over the nodes that reach the
      goal, renumbered in breadth-first (hop) order from the goal (:mod:`hioc.planning.layout`;
      computed once per graph and goal and cached, since it involves no costs), over-relaxed once
      the observed contraction rate allows. ``phi = 0`` (``y = Z``) where the values span well inside
      float range, else an upper bound of ``J`` from one min-plus pass; the sweeps start from below.
      Stops when the estimated distance to the fixed point is below ``tol``. If the partition
      function is infinite, :class:`hioc.DivergenceError` is raised on proof (row sums, a
      Collatz-Wielandt bound from the iterate, or a direct sparse solve). Where the values leave
      float range it falls back to the Dijkstra start (potential ``J``, nodes by increasing ``J``)
      and, where ``J - V`` exceeds the float range, to log-space soft Bellman sweeps (``parallel``
      threads).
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
        example the previous step of a fit: its layout is reused without a cache look-up. The result
        is the same fixed point; ``hard`` is None unless the solve fell back to the Dijkstra start.

    Returns
    -------
    SoftCostToGo
    """
    c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    horizon = check_horizon(horizon)
    check_iteration(tol, max_sweeps)
    if horizon is not None:
        return _soft_finite(graph, c, goal, horizon)
    if _usable_warm_start(warm_start, graph, goal):
        layout = warm_start.system.layout
    else:
        layout = goal_layout(graph, goal)
    result = _solve_on_layout(graph, c, goal, layout, tol, max_sweeps)
    if result is not None:
        return result
    # The path weights span more than float range (or a value left it during the sweeps): start
    # from the Dijkstra cost-to-go J, in the order of J, with the log-space fallback.
    return dijkstra_start(graph, c, goal, tol, max_sweeps, parallel)


def dijkstra_start(graph: Graph, c: np.ndarray, goal: int, tol: float, max_sweeps: int,
                   parallel: bool = True) -> SoftCostToGo:  # fmt: skip
    """The infinite-horizon solve from the Dijkstra cost-to-go ``J``, in the order of ``J``.

    Inputs validated. :func:`soft_cost_to_go` falls back to it where the hop-order solve cannot
    work in float range; it handles every case (with the log-space sweeps for ``J - V`` beyond
    float range) and was the only solver before the layouts.
    """
    hard = cost_to_go(graph, c, goal)
    check_cost_scale(hard.values, goal)
    return _solve_cold(graph, c, goal, hard, tol, max_sweeps, parallel)


LINEAR_RANGE = 600.0
"""Largest ``max upper + max cost`` (nats) for which the hop-order solve uses no potential
(``y = Z``): every coefficient ``exp(-c)``, every ``Z`` and every product ``exp(-c) Z`` then stays a
normal float (above e^-708), so nothing underflows or turns subnormal."""


POTENTIAL_PASSES = 8
"""Extra min-plus passes at most that tighten the path-cost potential towards ``J`` (each about the
cost of a sweep; on grids the hop order settles ``J`` in a few)."""


def _solve_on_layout(graph, c, goal, layout, tol, max_sweeps) -> SoftCostToGo | None:
    """The infinite-horizon solve on the goal's hop-order layout (no Dijkstra, no renumbering).

    One pass over the edges gives the weights ``exp(-c)``, the row-sum certificate and an upper
    bound ``U >= J >= V`` (the cost of one path from every node). Where the values span well inside
    float range the unknown is ``y = Z = exp(-V)`` itself, started from ``exp(-U) <= Z`` (from
    below); otherwise ``U`` serves as the potential (``y = exp(U - V) >= 1`` from ``y = 1``).
    Returns None where the cold start must decide: costs or values out of range for this form.
    Raises DivergenceError on proof of divergence and ConvergenceError past ``max_sweeps``, as the
    cold start does.
    """
    n = layout.order.size
    weights = np.empty(layout.heads.size)
    upper = np.empty(n)
    row_max, row_min, cost_max = layout_pass(
        layout.indptr, layout.heads, layout.edges, c, weights, upper
    )
    top = float(upper.max(initial=0.0))
    if not top <= SOFT_MAX_COST:
        return None  # the cold start measures J and explains
    if top + cost_max < LINEAR_RANGE:
        phi = np.zeros(n)
        coef = weights
        y = np.exp(-upper)
    else:
        # The potential: U tightened towards J (coefficients exp(U(s) - c - U(t)) <= e^(U - J)(s)).
        for _ in range(POTENTIAL_PASSES):
            if relax_upper(layout.indptr, layout.heads, layout.edges, c, upper) == 0.0:
                break
        phi = upper
        coef = np.empty_like(weights)
        with np.errstate(over="ignore"):
            K.ordered_coef(layout.indptr, layout.heads, layout.edges, c, phi, coef)
        if not coef.max(initial=0.0) <= OVERFLOW:  # U still far above J somewhere
            return None
        y = np.ones(n)
    ordered = OrderedSystem(layout.order, layout.indptr, layout.heads, layout.edges, phi, coef,
                            layout=layout)  # fmt: skip
    judge = Judge(graph, c, goal, ordered, row_max < 1.0)
    # Every row's out-weights sum to at least one: rho >= 1 (x = 1 on all of R). Subtler divergence
    # is found from the sweeps' iterate when they stall (the cold start also prunes x = 1 first).
    if n > 1:
        judge.raise_if_divergent(row_min, n - 1, 0)
    y, run = solve_linear(ordered, tol, max_sweeps, y, stall=judge.stall_linear(y))
    if run.status == "stopped":
        y, run.error = judge.solve_directly(ordered, y, tol, run, max_sweeps)
    elif run.status == "budget":
        _raise_stalled(tol, max_sweeps, run)
    elif not run.converged:
        return None  # y left float range: the cold start's log-space sweeps take over
    if not y.min(initial=1.0) > 1e-300:
        return None
    return _linear_result(graph, c, goal, ordered, y, run, None)


def _solve_cold(graph, c, goal, hard, tol, max_sweeps, parallel) -> SoftCostToGo:
    """The infinite-horizon solve from the Dijkstra start, with the divergence decision.

    The row-sum certificate is checked first; the stall handler looks for evidence of divergence
    whenever the sweeps stop contracting; a stalled or hopelessly slow solve ends in a direct sparse
    solve (see :mod:`hioc.planning.divergence`).
    """
    ordered = OrderedSystem.build(graph, c, hard)
    reach = np.isfinite(hard.values)
    # x = 1 on R, one compiled pass: the row-sum certificate and, failing it, loops of weight >= 1.
    row_sums, theta, size = unit_bounds(graph, c, goal, reach, rounds=10)
    judge = Judge(graph, c, goal, ordered, row_sums < 1.0)
    judge.raise_if_divergent(theta, size, 0)
    y = np.ones(ordered.order.size)
    y, run = solve_linear(ordered, tol, max_sweeps, y, stall=judge.stall_linear(y))
    if run.converged:
        return _linear_result(graph, c, goal, ordered, y, run, hard)
    if run.status == "stopped":
        y, error = judge.solve_directly(ordered, y, tol, run, max_sweeps)
        run.error = error
        return _linear_result(graph, c, goal, ordered, y, run, hard)
    if run.status == "budget":
        _raise_stalled(tol, max_sweeps, run)
    # The scaled partition function left float range (J - V > ~575: astronomically many near-optimal
    # paths): iterate in log space from the Dijkstra start instead.
    values = hard.values.copy()
    run = _solve_log_space(graph, c, goal, hard.order, values, tol, max_sweeps, parallel, judge)
    if run.converged:
        return SoftCostToGo(
            values, goal, None, None, len(run.deltas), run.deltas[-1], run.error, hard, None,
            graph, c,
        )  # fmt: skip
    if run.status == "stopped":
        # Re-centred on the current estimate, y = exp(V_k - V) is near one: solve that directly.
        recentred = ordered.reweighted(c, values[ordered.order])
        y, error = judge.solve_directly(
            recentred, np.ones(ordered.order.size), tol, run, max_sweeps
        )
        run.error = error
        return _linear_result(graph, c, goal, recentred, y, run, hard)
    _raise_stalled(tol, max_sweeps, run)


def _raise_stalled(tol: float, max_sweeps: int, run: Sweeps) -> None:
    raise ConvergenceError(
        f"soft values did not reach tol={tol:g} in {max_sweeps} sweeps (last change "
        f"{run.deltas[-1]:.3g}, contraction rate {run.rate:.6f} over the last 10); too close to "
        "divergence to solve to tol within max_sweeps. Raise max_sweeps, raise the costs or pass a "
        "horizon."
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
        and ordered.layout is not None
        and ordered.layout.goal == goal
    )


def _linear_result(graph, costs, goal, ordered, y, run: Sweeps, hard) -> SoftCostToGo:
    values = np.full(graph.n_nodes, np.inf)
    values[ordered.order] = ordered.phi - np.log(y)
    ordered.y = y
    return SoftCostToGo(
        values, goal, None, None, len(run.deltas), run.deltas[-1], run.error, hard, ordered,
        graph, costs,
    )  # fmt: skip


def _solve_log_space(graph, c, goal, order, values, tol, max_sweeps, parallel, judge) -> Sweeps:
    """Gauss-Seidel soft Bellman sweeps in log space (in place), judged as the linear sweeps are."""
    big = parallel and graph.n_edges >= K.PARALLEL_MIN_SIZE

    def sweep(_omega: float) -> float:
        threads = K.usable_threads() if big else 1
        if threads > 1:
            before = numba.get_num_threads()
            numba.set_num_threads(threads)
            try:
                return float(K.soft_sweep_parallel(
                    graph.indptr, graph.heads, c, order, goal, values, 256, threads
                ))  # fmt: skip
            finally:
                numba.set_num_threads(before)
        return float(K.soft_sweep_serial(graph.indptr, graph.heads, c, order, goal, values))

    return iterate(sweep, tol, max_sweeps, relax=False, stall=judge.stall_log(values),
                   patience=lambda: judge.ordered.hop_depth)  # fmt: skip


def _soft_finite(graph: Graph, c: np.ndarray, goal: int, horizon: int) -> SoftCostToGo:
    """Exactly ``horizon`` synchronous sweeps from ``V_0`` (no Dijkstra: nothing here needs it)."""
    check_memory(
        8.0 * (horizon + 1) * graph.n_nodes,
        f"soft values for horizon={horizon} on {graph.n_nodes} nodes (one row of V per step left)",
        "Pass a shorter horizon, or horizon=None for paths of any length.",
    )
    blocks = step_blocks(horizon, graph.n_edges)
    if horizon * graph.n_edges >= 10**9:  # minutes of work: show it on a terminal
        blocks = progress(blocks, total=len(blocks), desc="soft values by horizon")
    weights = z = None
    top_cost = float(c.max(initial=0.0))
    if top_cost <= LINEAR_RANGE:
        rev_indptr, _, rev_tails = graph.reverse
        depth = int(hop_depth(rev_indptr, rev_tails, goal, graph.n_nodes, horizon))
        if depth <= horizon and depth * top_cost <= LINEAR_RANGE:
            # Every node that reaches the goal does so within the horizon (most Z_h are non-zero:
            # where few are, the log-space steps skip them and are faster), and every finite V_h is
            # at most the cost of a path of `depth` edges, so V_h <= 600: Z_h = exp(-V_h), the
            # weights exp(-c) and their products stay normal floats, and Z_h = W Z_{h-1}
            # (multiply-adds only) is exact to rounding. Unless Z overflows (huge numbers of
            # cheap paths), the log-space steps below are not needed.
            weights = np.exp(-c)
            by_h = np.zeros((horizon + 1, graph.n_nodes))
            by_h[0, goal] = 1.0
            for first, last in blocks:
                K.linear_steps(graph.indptr, graph.heads, weights, goal, by_h, first, last)
            z = by_h.copy() if by_h.nbytes <= K.KEEP_Z_BYTES else None
            if not K.values_from_z(by_h) < 1e250:
                weights = z = None
    if weights is None:
        by_h = np.empty((horizon + 1, graph.n_nodes))
        by_h[0] = np.inf
        by_h[0, goal] = 0.0
        for first, last in blocks:
            K.soft_sweeps_jacobi(graph.indptr, graph.heads, c, goal, by_h, first, last)
    top = by_h[horizon][np.isfinite(by_h[horizon])].max(initial=0.0)
    if top > SOFT_MAX_COST:
        check_cost_scale(by_h[horizon], goal)
    return SoftCostToGo(
        by_h[horizon].copy(), goal, horizon, by_h, horizon, 0.0, 0.0, None, None, graph, c,
        weights, z,
    )  # fmt: skip


STEP_BLOCK = 1 << 22
"""Edge-steps of the finite-horizon passes per kernel call (see :func:`step_blocks`)."""


def step_blocks(horizon: int, n_edges: int) -> list[tuple[int, int]]:
    """``(first, last)`` runs of steps ``1..horizon`` for one kernel call each: about 4M edge-steps a
    call, so small graphs pay one dispatch in all, and large ones re-decide their threads (see
    :func:`hioc.planning.kernels.usable_threads`) every few milliseconds."""
    per = max(1, STEP_BLOCK // max(n_edges, 1))
    return [(h, min(h + per, horizon + 1)) for h in range(1, horizon + 1, per)]


def resolve_soft(
    graph: Graph, costs: Any, goal: int, horizon: int | None, values: SoftCostToGo | None
):
    """Return validated costs and soft values, reusing ``values`` if it matches.

    Costs that are the very array ``values`` was solved with, and that nobody can have changed
    since (read-only all the way down, :func:`hioc._graph_arrays.is_frozen`), were checked then
    and are not checked again (a 4.2M-edge graph: ~4 ms a call)."""
    if (
        isinstance(values, SoftCostToGo)
        and values.graph is graph
        and values.costs is costs
        and is_frozen(costs)
    ):
        c = costs
    else:
        c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    horizon = check_horizon(horizon)
    if values is None:
        return c, soft_cost_to_go(graph, c, goal, horizon)
    if horizon is None and isinstance(values, SoftCostToGo):
        horizon = values.horizon  # the precomputed values say which distribution is meant
    if isinstance(values, SoftCostToGo) and (
        values.graph is not graph or (values.costs is not c and not np.array_equal(values.costs, c))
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
