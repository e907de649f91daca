"""When the soft-value sweeps stall: divergence on proof, else an exact or certified solve.

:class:`Judge` is asked by the sweeps (see :func:`hioc.planning.linear.iterate`) whenever they stop
contracting or cannot reach the tolerance within the budget. It raises
:class:`hioc.DivergenceError` only on a proof that the spectral radius is at least one (a
Collatz-Wielandt lower bound, a singular or sign-changing direct solve); otherwise it solves the
system re-centred on the iterate, directly where the LU is small
(:func:`hioc.planning.divergence.direct_plan` counts it before anything is built), else from a
Perron vector estimate with a proven error bound (:mod:`hioc.planning.spectral`). Where neither
decides (the spectral radius within rounding of one), :class:`hioc.ConvergenceError` says so: the
decision never waits on more sweeps and never builds a factor larger than the bounds.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from hioc.graph import Graph
from hioc.planning.divergence import (
    DIRECT_MAX_FILL,
    direct_plan,
    growth_lower_bound,
    raise_divergence,
    raise_too_close,
    solve_direct,
)
from hioc.planning.linear import OrderedSystem, Sweeps
from hioc.planning.spectral import certified_solve, perron_estimate

__all__ = ["Judge"]


class Judge:
    """Decides, when the sweeps stall, between divergence, more sweeps and a solve (see the module)."""

    def __init__(self, graph: Graph, costs: np.ndarray, goal: int, ordered: OrderedSystem,
                 certified: bool) -> None:  # fmt: skip
        self.graph, self.costs, self.goal, self.ordered = graph, costs, goal, ordered
        self.certified = certified

    def look_for_divergence(
        self, sweep_no: int, candidates: list[np.ndarray], rounds: int = 60
    ) -> float:
        """Raise DivergenceError if one of the candidate vectors (log x on the ordered nodes) proves
        rho >= 1. ``x = 1`` on the nodes that reach the goal is always tried as well. Returns the
        best lower bound found (0 where none)."""
        if self.certified:
            return 0.0
        order = self.ordered.order
        best = 0.0
        for cand in [np.zeros(order.size), *candidates]:
            log_x = np.full(self.graph.n_nodes, -np.inf)
            log_x[order] = cand
            theta, size = growth_lower_bound(
                self.graph, self.costs, self.goal, log_x, rounds=rounds
            )
            self.raise_if_divergent(theta, size, sweep_no)
            best = max(best, theta)
        return best

    def raise_if_divergent(self, theta: float, size: int, sweep_no: int) -> None:
        """Raise DivergenceError when the bound ``theta`` (on ``size`` nodes) is at least one."""
        if theta >= 1.0:
            raise_divergence(
                f"the weighted adjacency exp(-cost) has spectral radius >= {theta:.6g} (on "
                f"{size} nodes that reach the goal, path weights grow by at least that factor "
                f"per step; a Collatz-Wielandt bound "
                + (
                    f"from the iterate after {sweep_no} sweeps)"
                    if sweep_no
                    else "from the edge weights)"
                )
            )

    def _decide(self, sweep_no: int, hopeless: bool) -> bool:
        if hopeless:
            return True  # too slow for the budget: solve directly (or report) now
        if self.certified:
            return False  # a certified system only climbs for a while: keep sweeping
        # Undecided after a long climb: a direct or a spectral solve decides, with bounded work.
        return sweep_no >= 80

    def stall_linear(self, y: np.ndarray):
        phi = self.ordered.phi
        previous: list[np.ndarray] = []

        def stall(sweep_no: int, rate: float, hopeless: bool) -> bool:
            with np.errstate(divide="ignore", invalid="ignore"):
                candidates = [np.log(y) - phi]
                if previous:
                    candidates.append(np.log(y - previous[0]) - phi)
            self.look_for_divergence(sweep_no, candidates)
            previous[:] = [y.copy()]
            return self._decide(sweep_no, hopeless)

        return stall

    def stall_log(self, values: np.ndarray):
        order = self.ordered.order
        previous: list[np.ndarray] = []

        def stall(sweep_no: int, rate: float, hopeless: bool) -> bool:
            v = values[order]
            candidates = [-v]
            if previous:
                with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                    # log(exp(-v) - exp(-v_prev)) where the values fell
                    candidates.append(-v + np.log1p(-np.exp(v - previous[0])))
            self.look_for_divergence(sweep_no, candidates)
            previous[:] = [v.copy()]
            return self._decide(sweep_no, hopeless)

        return stall

    def solve_directly(self, ordered: OrderedSystem, y: np.ndarray, tol: float, run: Sweeps,
                       max_sweeps: int) -> tuple[np.ndarray, float]:  # fmt: skip
        """The exact ``y`` of the system re-centred on the iterate ``y`` (R,) and its error in V.

        A sparse LU where :func:`direct_plan` finds its factor small, else
        :meth:`solve_spectrally`."""
        rows = np.repeat(np.arange(ordered.order.size), np.diff(ordered.indptr))
        coef = ordered.coef * y[ordered.heads] / y[rows]
        rhs = np.zeros(y.size)
        rhs[0] = 1.0 / y[0]
        plan = direct_plan(ordered.indptr, ordered.heads)
        if plan is None:
            return self.solve_spectrally(ordered, y, coef, rhs, tol, run, max_sweeps)
        sol = solve_direct(ordered.indptr, ordered.heads, coef, rhs, relative=True, condition=True,
                           plan=plan)  # fmt: skip
        if sol.x is None:
            if self.certified:
                raise_too_close(tol, run.rate, max_sweeps,
                                "a direct solve finds the system singular to working precision")  # fmt: skip
            raise_divergence(
                "I - exp(-cost) on the nodes that reach the goal is singular (a sparse LU finds a "
                "zero pivot), so 1 is an eigenvalue and the spectral radius is >= 1"
            )
        if sol.x.min() <= 0.0:
            if self.certified or sol.backward_error > 1e-10:
                raise_too_close(tol, run.rate, max_sweeps,
                                "a direct solve is not accurate enough to decide "
                                f"(backward error {sol.backward_error:.2g})")  # fmt: skip
            bad = int(ordered.order[int(np.argmin(sol.x))])
            raise_divergence(
                "the linear system Z = exp(-cost) Z + (weights into the goal) has no positive "
                f"solution (a direct sparse solve gives Z <= 0 at node {bad}), which happens exactly "
                "when exp(-cost) on the nodes that reach the goal has spectral radius >= 1"
            )
        rounding = self._rounding(ordered) * sol.condition
        error = max(sol.correction, rounding)
        if not error <= tol or sol.backward_error > 1e-8:
            raise_too_close(tol, run.rate, max_sweeps,
                            f"a direct solve is accurate only to about {error:.2g} in V (the "
                            f"rounding of the costs is amplified {sol.condition:.3g} times)")  # fmt: skip
        return y * sol.x, error

    def _rounding(self, ordered: OrderedSystem) -> float:
        """Every coefficient ``exp(phi(s) - c_e - phi(t))`` carries a rounding error of a few ulps
        of its argument; near divergence the solution amplifies it by the condition number."""
        scale = max(
            float(np.abs(ordered.phi).max(initial=0.0)), float(self.costs.max(initial=0.0)), 1.0
        )
        return 4.0 * float(np.spacing(scale))

    def solve_spectrally(self, ordered: OrderedSystem, y: np.ndarray, coef: np.ndarray,
                         rhs: np.ndarray, tol: float, run: Sweeps,
                         max_sweeps: int) -> tuple[np.ndarray, float]:  # fmt: skip
        """Decide and solve ``z = rhs + C z`` (``C`` the re-centred ``coef``) without factoring.

        A Collatz-Wielandt lower bound of at least one from a Perron vector estimate of ``C``
        (:func:`perron_estimate`) raises DivergenceError; a certified GMRES solve
        (:func:`certified_solve`) proves ``rho < 1`` and bounds the error of every entry.
        Otherwise (``rho`` too close to one for either) ConvergenceError. Returns
        ``(y * z, error in V)``.
        """
        n = ordered.order.size
        C = sp.csr_matrix((coef, ordered.heads, ordered.indptr), shape=(n, n))
        perron, estimate = perron_estimate(C)
        with np.errstate(divide="ignore"):
            candidate = np.log(perron) + np.log(y) - ordered.phi
        theta = self.look_for_divergence(len(run.deltas), [candidate], rounds=200)
        z, w, bound = certified_solve(C, rhs, tol, np.ones(n))
        why = (
            f"a direct solve would factor more than {DIRECT_MAX_FILL:,} entries, a Collatz-"
            f"Wielandt bound from a Perron vector estimate (rho ~ {estimate:.9g}) only gives "
            f"rho >= {theta:.9g}, and "
        )
        if z is None:
            raise_too_close(tol, run.rate, max_sweeps,
                            why + "GMRES finds no certificate that rho < 1")  # fmt: skip
        # Coefficient rounding (relative eps) moves z by at most eps (I - C)^-1 C z <= eps max(Cz) w.
        rounding = self._rounding(ordered) * float(np.max(C @ z)) * float(np.max(w / z))
        error = -np.log1p(-bound) + rounding if bound < 1.0 else np.inf
        if not error <= tol:
            raise_too_close(tol, run.rate, max_sweeps,
                            why + f"a GMRES solve is certified to {error:.2g} in V only")  # fmt: skip
        return y * z, float(error)
