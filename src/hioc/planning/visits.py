"""The forward pass: expected edge visits under the MaxEnt path distribution.

The occupancy ``D`` (expected visits of every node) solves ``D(v) = p0(v) + sum_{e=(u,v), u != goal}
D(u) pi_e`` with ``pi`` the soft policy; the visits of ``e = (u, v)`` are ``D(u) pi_e`` (Ziebart et al.
2008's forward pass). The MaxEnt gradient is the demonstrated feature counts minus the features summed
with these visits.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc.errors import ConvergenceError
from hioc.graph import Graph
from hioc.planning import kernels as K
from hioc.planning.checks import check_iteration, check_reachable, start_mass
from hioc.planning.divergence import DIRECT_MAX_NODES, solve_direct
from hioc.planning.layout import inverse_row_totals, scatter_flows, transposed_policy
from hioc.planning.linear import OrderedSystem, contraction_rate, sor
from hioc.planning.soft import SoftCostToGo, resolve_soft, step_blocks

__all__ = ["expected_edge_visits"]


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
    c, soft = resolve_soft(graph, costs, goal, horizon, values)
    check_iteration(tol, max_sweeps)
    p0 = start_mass(graph, start)
    check_reachable(soft.values, soft.goal, soft.horizon, p0)
    mass = p0.sum()
    if soft.horizon is not None and soft.linear_z is not None and soft.linear_weights is not None:
        return _visits_linear_z(graph, soft, p0)
    if soft.horizon is None and soft.system is not None and soft.system.y is not None:
        return _visits_ordered(graph, soft.system, p0, tol, max_sweeps)  # needs no in-edge CSR
    rev_indptr, rev_edges, rev_tails = graph.reverse
    if soft.horizon is not None:
        buf = np.zeros((2, graph.n_nodes))
        buf[0] = p0
        buf[0, soft.goal] = 0.0
        visits = np.zeros(graph.n_edges)
        done = 0
        zbuf = np.empty((3, graph.n_nodes)) if soft.linear_weights is not None else None
        for first, last in step_blocks(soft.horizon, graph.n_edges):
            steps = last - first  # the same runs, walked from the far end
            top = soft.horizon - done
            if zbuf is not None:  # the values came from the linear form: exp per node, not edge
                K.linear_visit_steps(
                    rev_indptr, rev_edges, rev_tails, soft.linear_weights, soft.goal,
                    soft.by_horizon, top, top - steps, buf, done, zbuf, visits,
                )  # fmt: skip
            else:
                K.visit_steps(
                    rev_indptr, rev_edges, rev_tails, c, soft.goal, soft.by_horizon, top,
                    top - steps, buf, done, visits,
                )  # fmt: skip
            done += steps
        return visits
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
        rate = contraction_rate(deltas, 1)
        # Settled: the last change is small, and so is the geometric tail still to come.
        settled = delta <= tol * mass and (rate >= 1.0 or delta * rate / (1.0 - rate) <= tol * mass)
        if settled and abs(absorbed - mass) <= tol * mass:
            return occ[graph.tails] * pi
    if graph.n_nodes <= DIRECT_MAX_NODES:
        occ = _occupancy_directly(rev_indptr, rev_tails, rev_pi, p0, tol * mass)
        if occ is not None:
            return occ[graph.tails] * pi
    _raise_visits_stalled(max_sweeps, mass - occ[soft.goal], mass, contraction_rate(deltas, 10))


def _visits_linear_z(graph: Graph, soft: SoftCostToGo, p0: np.ndarray) -> np.ndarray:
    """The finite-horizon forward pass on the linear form's ``Z_h`` rows: multiply-adds only (see
    :func:`hioc.planning.kernels.linear_ratio_steps`), over the in-edges, in blocks of steps."""
    rev_indptr, rev_edges, rev_tails = graph.reverse
    z = soft.linear_z
    buf = np.zeros((2, graph.n_nodes))
    np.divide(p0, z[soft.horizon], out=buf[0], where=z[soft.horizon] > 0.0)
    buf[0, soft.goal] = 0.0
    rev_weights = soft.linear_weights[rev_edges]
    rev_visits = np.zeros(graph.n_edges)
    blocks = step_blocks(soft.horizon, graph.n_edges)
    padded = None
    if blocks[0][1] - blocks[0][0] >= K.PADDED_MIN_STEPS:  # near-constant in-degree: padded rows
        tails, weights = K.padded_rows(rev_indptr, rev_tails, rev_weights, soft.goal)
        padded = np.zeros(tails.shape) if tails.size else None
    done = 0
    for first, last in blocks:
        top = soft.horizon - done  # the same runs, walked from the far end
        if padded is not None:
            K.padded_ratio_steps.sized(tails.size, tails, weights, soft.goal, z, top,
                                       top - (last - first), buf, done, padded)  # fmt: skip
        else:
            K.linear_ratio_steps(rev_indptr, rev_tails, rev_weights, soft.goal, z, top,
                                 top - (last - first), buf, done, rev_visits)  # fmt: skip
        done += last - first
    if padded is not None:
        K.unpad_rows(rev_indptr, padded, rev_visits)
    visits = np.empty(graph.n_edges)
    visits[rev_edges] = rev_visits
    return visits


def _visits_ordered(
    graph: Graph, ordered: OrderedSystem, p0: np.ndarray, tol: float, max_sweeps: int
):
    """Forward pass on the renumbered graph: SOR sweeps on ``D = p0 + P^T D``, farthest node first.

    The policy ``P`` is transposed once (in-edges of every node), so each sweep pulls mass from the
    predecessors; in decreasing J order, mass that flows towards the goal moves on in the same sweep.
    """
    y = ordered.y
    inv_totals = np.empty_like(y)
    inverse_row_totals(ordered.indptr, ordered.heads, ordered.coef, y, inv_totals)
    t_indptr, t_tails, t_perm = ordered.transpose
    t_pi = np.empty_like(ordered.coef)
    transposed_policy(t_indptr, t_tails, t_perm, ordered.coef, y, inv_totals, t_pi)
    rhs = p0[ordered.order]
    mass = rhs.sum()
    # The backward solve's relaxation usually suits the forward system too; if it does not, plain
    # Gauss-Seidel always converges here (the policy is absorbing at the goal). Sweeps too slow for
    # the budget (near divergence) hand over to a direct sparse solve.
    for omega in dict.fromkeys([ordered.omega or 1.0, 1.0]):
        occupancy = rhs.copy()
        run = sor(t_indptr, t_tails, t_pi, rhs, occupancy, tol * mass, max_sweeps,
                  backwards=True, relative=False, omega=omega,
                  scale=lambda occ=occupancy: max(mass, float(occ.max())),
                  stall=lambda _sweep, _rate, hopeless: hopeless,
                  patience=lambda: ordered.hop_depth)  # fmt: skip
        if run.status in ("converged", "stopped"):
            break
    if not run.converged:
        direct = None
        if ordered.order.size <= DIRECT_MAX_NODES and run.status != "budget":
            direct = _occupancy_directly(t_indptr, t_tails, t_pi, rhs, tol * mass)
        if direct is None:
            _raise_visits_stalled(max_sweeps, abs(mass - occupancy[0]), mass, run.rate)
        occupancy = direct
    out = np.zeros(graph.n_edges)
    scatter_flows(ordered.indptr, ordered.heads, ordered.edges, ordered.coef, y, inv_totals,
                  occupancy, out)  # fmt: skip
    return out


def _occupancy_directly(indptr, cols, coef, rhs, atol: float) -> np.ndarray | None:
    """``D = rhs + C D`` by a sparse LU; None unless accurate to ``atol`` and non-negative."""
    sol = solve_direct(indptr, cols, coef, rhs, relative=False)
    if sol.x is None or sol.correction > atol or sol.x.min() < -atol:
        return None
    return np.maximum(sol.x, 0.0)


def _raise_visits_stalled(max_sweeps: int, left: float, mass: float, rate: float) -> None:
    raise ConvergenceError(
        f"expected visits did not settle in {max_sweeps} passes ({left:.3g} of the start mass "
        f"{mass:.6g} not yet absorbed at the goal, contraction rate {rate:.6f} per pass): too close "
        "to divergence to solve to tol, the paths loop a lot. Raise max_sweeps or tol, raise the "
        "costs or pass a horizon."
    )
