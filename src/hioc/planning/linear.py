"""The scaled linear system of the soft cost-to-go and the sweeps that solve it.

With a potential ``phi`` (the hard cost-to-go J, or earlier soft values) write
``Z(s) = exp(-phi(s)) y(s)``. The soft Bellman equation becomes linear,

    y(s) = sum_{e=(s,t)} a_e y(t),   a_e = exp(phi(s) - c_e - phi(t)),   y(goal) = 1,

and ``V = phi - log y``. :class:`OrderedSystem` holds it on the graph renumbered by increasing
potential (restricted to the nodes that reach the goal); :func:`sor` runs successive over-relaxation
sweeps on any system ``x = rhs + C x`` of that shape and decides when to stop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hioc.graph import Graph
from hioc.planning import kernels as K
from hioc.planning.hard import CostToGo
from hioc.planning.layout import GoalLayout, hop_depth

__all__ = [
    "OVERFLOW",
    "OrderedSystem",
    "Sweeps",
    "contraction_rate",
    "iterate",
    "solve_linear",
    "sor",
]


@dataclass(eq=False)
class OrderedSystem:
    """The graph renumbered by a potential, restricted to the R nodes that reach the goal.

    ``order`` (R,) the original ids by increasing potential (the goal first), ``indptr`` (R+1,),
    ``heads`` (E_R,) as ranks, ``edges`` (E_R,) the original edge ids, ``phi`` (R,) the potential
    (J for a cold start, earlier soft values for a warm one), ``coef`` (E_R,) the scaled weights
    ``a_e = exp(phi(s) - c_e - phi(t))``; ``y`` (R,) = ``exp(phi - V)`` once solved. ``layout`` is
    the :class:`hioc.planning.layout.GoalLayout` the structure comes from (None for the order of
    ``J``); it keeps the transpose for every cost vector.
    """

    order: np.ndarray
    indptr: np.ndarray
    heads: np.ndarray
    edges: np.ndarray
    phi: np.ndarray
    coef: np.ndarray
    y: np.ndarray | None = None
    omega: float | None = None
    layout: GoalLayout | None = field(default=None, repr=False)
    _transpose: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _depth: int | None = field(default=None, repr=False)

    @property
    def hop_depth(self) -> int:
        """The largest hop distance to the goal of the R nodes (the sweeps' patience, see
        :func:`iterate`); computed from the transpose on first use."""
        if self.layout is not None:
            return self.layout.hop_depth
        if self._depth is None:
            t_indptr, t_tails, _ = self.transpose
            n = self.order.size
            self._depth = int(hop_depth(t_indptr, t_tails, 0, n, n))
        return self._depth

    @property
    def transpose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """In-edges of the renumbered graph: ``(indptr (R+1,), tails (E_R,), perm (E_R,))``."""
        if self.layout is not None:
            return self.layout.transpose
        if self._transpose is None:
            n = self.order.size
            t_indptr = np.zeros(n + 1, dtype=np.int64)
            t_tails = np.empty(self.heads.size, dtype=np.int32)
            t_perm = np.empty(self.heads.size, dtype=self.edges.dtype)
            K.transpose_csr(self.indptr, self.heads, n, t_indptr, t_tails, t_perm)
            for a in (t_indptr, t_tails, t_perm):
                a.flags.writeable = False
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
        edges = np.empty(n_e, dtype=np.int32 if graph.n_edges < 2**31 else np.int64)
        coef = np.empty(n_e)
        K.ordered_fill(
            graph.indptr, graph.heads, costs, order, rank, hard.values, indptr, heads, edges, coef
        )
        # Read-only, and the edge ids of GoalLayout's dtype: the kernels then see the argument
        # types of the layout's arrays and compile once for both (numba compiles a kernel per
        # combination of dtypes and writability: 6 planning kernels had two builds each).
        for a in (indptr, heads, edges):
            a.flags.writeable = False
        return cls(order, indptr, heads, edges, hard.values[order], coef)

    def reweighted(self, costs: np.ndarray, phi: np.ndarray) -> OrderedSystem:
        """The same renumbered structure with new costs and potential ``phi`` (R,), in rank order."""
        coef = np.empty_like(self.coef)
        K.ordered_coef(self.indptr, self.heads, self.edges, costs, phi, coef)
        return OrderedSystem(
            self.order, self.indptr, self.heads, self.edges, phi, coef,
            omega=self.omega, layout=self.layout, _transpose=self._transpose, _depth=self._depth,
        )  # fmt: skip


OVERFLOW = 1e250  # y = exp(J - V) beyond this hands over to the log-space iteration


@dataclass
class Sweeps:
    """How a run of sweeps ended.

    Attributes
    ----------
    deltas : list of float
        The largest change of every sweep.
    status : str
        "converged" (estimated error below tol), "overflow" (the iterate left float range),
        "stopped" (the stall handler asked to stop: the sweeps are too slow or not contracting) or
        "budget" (max_sweeps reached).
    error : float
        Estimated distance to the fixed point (``inf`` unless converged).
    omega : float
        The relaxation factor in use at the end.
    rate : float
        Contraction rate of the changes over the last 10 sweeps (1.0 if unknown).
    """

    deltas: list[float]
    status: str
    error: float
    omega: float
    rate: float

    @property
    def converged(self) -> bool:
        return self.status == "converged"


Stall = Callable[[int, float, bool], bool]
"""``stall(sweep, rate, hopeless) -> stop``: called when the sweeps do not contract (``rate >= 1``)
or cannot reach tol within the budget at the measured rate (``hopeless``); may raise. Returns True
to stop the sweeps."""


def solve_linear(
    ordered: OrderedSystem,
    tol: float,
    max_sweeps: int,
    y0: np.ndarray | None = None,
    stall: Stall | None = None,
    omega: float | None = None,
) -> tuple[np.ndarray, Sweeps]:
    """SOR sweeps on the scaled system for ``y`` from ``y0`` (default: ones, the Dijkstra start).

    Returns the iterate (R,) and how the sweeps ended; ``ordered.omega`` keeps the relaxation.
    ``omega`` skips the warm-up with a known relaxation (when resuming).
    """
    y = np.ones(ordered.order.size) if y0 is None else y0
    rhs = np.zeros_like(y)
    rhs[0] = 1.0  # the goal's row has no entries: y(goal) = 1
    run = sor(
        ordered.indptr, ordered.heads, ordered.coef, rhs, y, tol, max_sweeps,
        backwards=False, relative=True, overflow=OVERFLOW, stall=stall, omega=omega,
        patience=lambda: ordered.hop_depth,
    )  # fmt: skip
    ordered.omega = run.omega
    return y, run


def sor(indptr, cols, coef, rhs, x, tol, max_sweeps, *, backwards, relative, overflow=np.inf,
        omega: float | None = None, stall: Stall | None = None, scale: float | Callable[[], float] = 1.0,
        patience: int | Callable[[], int] = 0) -> Sweeps:  # fmt: skip
    """SOR sweeps on ``x = rhs + C x`` in place until the estimated error is below ``tol``.

    ``C`` is the CSR ``(indptr, cols, coef)``. See :func:`iterate`; "overflow" when ``x`` passes
    ``overflow``.
    """

    def sweep(w: float) -> float:
        return float(K.sor_sweep(indptr, cols, coef, rhs, x, w, backwards, relative))

    return iterate(sweep, tol, max_sweeps, omega=omega, relax=True, stall=stall, scale=scale,
                   patience=patience, out_of_range=lambda: x.max(initial=0.0) > overflow)  # fmt: skip


def iterate(
    sweep: Callable[[float], float],
    tol: float,
    max_sweeps: int,
    *,
    omega: float | None = None,
    relax: bool = True,
    out_of_range: Callable[[], bool] | None = None,
    stall: Stall | None = None,
    scale: float | Callable[[], float] = 1.0,
    patience: int | Callable[[], int] = 0,
) -> Sweeps:
    """Run ``sweep(omega) -> largest change`` until the estimated error is below ``tol``.

    With ``relax``, the first sweeps are plain Gauss-Seidel (omega = 1, convergent whenever the
    spectral radius is below one); from their contraction rate r the relaxation moves halfway to the
    classical optimum 2 / (1 + sqrt(1 - r)), and if the changes then grow three sweeps running it
    drops back to 1 for good. A known good ``omega`` (the backward solve's, for the forward pass on
    the same graph) skips the warm-up. The error bound is ``delta * r / (1 - r)``, r the last
    contraction.

    The changes alone never decide that the system diverges: early sweeps can climb for a long time
    on a convergent system. From sweep 20 on, when the 10-sweep contraction rate is at least one or
    too slow to reach ``tol`` within the budget (judged once the changes are below ``0.01 scale``,
    ``scale`` may be a callable, or from sweep ``max(160, patience)`` on), ``stall`` is asked (at
    sweeps 20, 40, 80, 160, ...) whether to stop; without ``stall`` the sweeps stop there.
    ``patience`` (or a callable giving it, read only when needed) is the hop depth of the graph
    from the goal: while the changes are large, a wave of them needs up to about one sweep per hop
    to cross the graph (a 1,000 x 1,000 grid: 327 sweeps of relative changes near 0.8, then done),
    and the rate read off it says nothing about the tail.
    """
    deltas: list[float] = []
    recent: list[float] = []  # the changes since omega last changed: the rates are read off these
    relaxed = omega is not None or not relax
    omega = 1.0 if omega is None else float(omega)
    next_ask = 20

    def ended(status: str, error: float = np.inf) -> Sweeps:
        return Sweeps(deltas, status, float(error), omega, contraction_rate(recent, 10))

    for sweep_no in range(1, max_sweeps + 1):
        delta = sweep(omega)
        deltas.append(delta)
        recent.append(delta)
        if not np.isfinite(delta) or (out_of_range is not None and out_of_range()):
            return ended("overflow")
        if delta == 0.0:
            return ended("converged", 0.0)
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
                return ended("converged", error)
        if len(recent) >= 20:
            rate10 = contraction_rate(recent, 10)
            # Extrapolate only in the asymptotic regime (changes below 1% of the scale): while a
            # wave of large changes crosses the graph, the rate says nothing about the tail.
            slow = 0.0 < rate10 < 1.0 and (
                np.log(tol * (1 - rate10) / delta) / np.log(rate10) > max_sweeps - sweep_no
            )
            hopeless = slow and delta <= 0.01 * (scale() if callable(scale) else scale)
            # Past the graph's hop depth a wave of large changes has crossed it: slow is hopeless.
            late = slow and sweep_no >= max(160, next_ask) and sweep_no >= _value(patience)
            hopeless = hopeless or late
            if (rate10 >= 1.0 and sweep_no >= next_ask) or hopeless:
                next_ask = 2 * sweep_no
                if stall is None or stall(sweep_no, rate10, hopeless):
                    return ended("stopped")
    return ended("budget")


def _value(x: int | Callable[[], int]) -> int:
    return int(x() if callable(x) else x)


def contraction_rate(deltas: list[float], window: int) -> float:
    """Geometric mean contraction of the changes over the last ``window`` sweeps (1.0 if unknown)."""
    if len(deltas) <= window or deltas[-1 - window] <= 0:
        return 1.0
    return (deltas[-1] / deltas[-1 - window]) ** (1.0 / window)
