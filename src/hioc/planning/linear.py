"""The scaled linear system of the soft cost-to-go and the sweeps that solve it.

With a potential ``phi`` (the hard cost-to-go J, or earlier soft values) write
``Z(s) = exp(-phi(s)) y(s)``. The soft Bellman equation becomes linear,

    y(s) = sum_{e=(s,t)} a_e y(t),   a_e = exp(phi(s) - c_e - phi(t)),   y(goal) = 1,

and ``V = phi - log y``. :class:`OrderedSystem` holds it on the graph renumbered by increasing
potential (restricted to the nodes that reach the goal); :func:`sor` runs successive over-relaxation
sweeps on any system ``x = rhs + C x`` of that shape and decides when to stop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hioc.errors import ConvergenceError, DivergenceError
from hioc.graph import Graph
from hioc.planning import kernels as K
from hioc.planning.hard import CostToGo

__all__ = [
    "OVERFLOW",
    "OrderedSystem",
    "contraction_rate",
    "iterate",
    "raise_divergence",
    "solve_linear",
    "sor",
]


@dataclass(eq=False)
class OrderedSystem:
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
    def build(cls, graph: Graph, costs: np.ndarray, hard: CostToGo) -> OrderedSystem:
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

    def reweighted(self, costs: np.ndarray, phi: np.ndarray) -> OrderedSystem:
        """The same renumbered structure with new costs and potential ``phi`` (R,), in rank order."""
        coef = np.empty_like(self.coef)
        K.ordered_coef(self.indptr, self.heads, self.edges, costs, phi, coef)
        return OrderedSystem(
            self.order, self.indptr, self.heads, self.edges, phi, coef,
            omega=self.omega, tree=self.tree, _transpose=self._transpose,
        )  # fmt: skip


OVERFLOW = 1e250  # y = exp(J - V) beyond this hands over to the log-space iteration


def solve_linear(ordered: OrderedSystem, tol: float, max_sweeps: int, y0: np.ndarray | None = None):
    """Solve the scaled system for ``y`` from ``y0`` (default: ones, the Dijkstra start).

    Returns (y or None on overflow, deltas, error bound).
    """
    y = np.ones(ordered.order.size) if y0 is None else y0
    rhs = np.zeros_like(y)
    rhs[0] = 1.0  # the goal's row has no entries: y(goal) = 1
    deltas, error, ordered.omega = sor(
        ordered.indptr, ordered.heads, ordered.coef, rhs, y, tol, max_sweeps,
        backwards=False, relative=True, overflow=OVERFLOW,
    )  # fmt: skip
    return (None if error is None else y), deltas, error


def sor(indptr, cols, coef, rhs, x, tol, max_sweeps, *, backwards, relative, overflow=np.inf,
         omega: float | None = None):  # fmt: skip
    """SOR sweeps on ``x = rhs + C x`` in place until the estimated error is below ``tol``.

    See :func:`iterate`; returns ``(deltas, error, omega)`` with ``error = None`` when ``x`` passed
    ``overflow``.
    """

    def sweep(w: float) -> float:
        return float(K.sor_sweep(indptr, cols, coef, rhs, x, w, backwards, relative))

    return iterate(sweep, tol, max_sweeps, omega=omega, relax=True,
                    out_of_range=lambda: x.max(initial=0.0) > overflow)  # fmt: skip


def iterate(sweep, tol, max_sweeps, *, omega=None, relax=True, out_of_range=None):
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
                raise_divergence(sweep_no, deltas)
            # Out of float range: whether Z is infinite or only astronomically large, the caller's
            # log-space iteration finds out.
            return deltas, None, omega
        if delta == 0.0:
            return deltas, 0.0, omega
        if omega > 1.0 and len(recent) >= 3 and recent[-1] > recent[-2] > recent[-3]:
            omega, recent = 1.0, []  # over-relaxation is unstable here: plain sweeps from now on
            continue
        if len(recent) == 5 and not relaxed:
            r = contraction_rate(recent, 3)
            if r < 1.0:
                omega, relaxed = 1.0 + 0.5 * (2.0 / (1.0 + np.sqrt(1.0 - r)) - 1.0), True
        rate = contraction_rate(recent, 1)
        if rate < 1.0:
            error = delta * rate / (1.0 - rate)
            if error <= tol and delta <= tol:
                return deltas, float(error), omega
        _check_progress(len(recent), recent, tol, max_sweeps - (sweep_no - len(recent)))
    _raise_stalled(tol, max_sweeps, deltas)


def contraction_rate(deltas: list[float], window: int) -> float:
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
    rate10 = contraction_rate(deltas, 10)
    if rate10 >= 1.0:
        raise_divergence(sweep, deltas)
    if (
        rate10 > 0.0
        and np.log(tol * (1 - rate10) / deltas[-1]) / np.log(rate10) > max_sweeps - sweep
    ):
        raise_divergence(sweep, deltas, rate10)


def _raise_stalled(tol: float, max_sweeps: int, deltas: list[float]) -> None:
    raise ConvergenceError(
        f"soft values did not reach tol={tol:g} in {max_sweeps} sweeps (last change "
        f"{deltas[-1]:.3g}); the partition function is close to diverging. Raise the costs, pass a "
        "horizon, or raise max_sweeps."
    )


def raise_divergence(sweep: int, deltas: list[float], rate: float | None = None) -> None:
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
