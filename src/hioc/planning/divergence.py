"""Deciding whether the MaxEnt partition function is finite, and solving it exactly when sweeps stall.

Let ``M`` be the weighted adjacency ``exp(-c)`` restricted to the nodes ``R`` that reach the goal, goal
removed (it is absorbing). ``Z = sum_k M^k b`` (``b``: the weight of the edges into the goal) is finite
exactly when the spectral radius ``rho(M) < 1``. Sweeps alone cannot tell: on a convergent system the
changes can climb for many sweeps before they fall. So the decision rests on facts about ``M``:

* **Certificate of convergence**: for any positive ``x``, ``rho(M) <= max_s (M x)_s / x_s``
  (Collatz-Wielandt). With ``x = 1`` this is the largest out-weight row sum (:func:`row_sum_bound`);
  below one the solver may keep sweeping and never reports divergence.
* **Evidence of divergence**: for any non-negative ``x != 0`` and any node set ``S``,
  ``rho(M) >= rho(M_SS) >= min_{s in S} (M_SS x)_s / x_s``. :func:`growth_lower_bound` takes ``x`` from
  the sweeps' iterate (which a divergent system fills with its growing Perron vector) and prunes ``S``
  to the nodes that grow; a bound of at least one proves ``Z`` infinite.
* **Exact solve in between**: ``(I - M) Z = b`` has a positive solution exactly when ``rho(M) < 1``
  (every node of ``R`` reaches the goal), so a direct sparse solve (:func:`solve_direct`) both answers
  and decides, on systems whose factor is small. What the factor costs is counted before anything is
  factored (:func:`direct_plan`: the exact fill of an LU without pivoting in a reverse Cuthill-McKee
  order, counted in at most ``DIRECT_MAX_FILL`` steps); the LU is then built in exactly that order, so
  its size is the count. Larger factors (7-D k-NN roadmaps fill in almost completely) are never
  built: :mod:`hioc.planning.spectral` decides and solves those from a Perron vector estimate.
"""

from __future__ import annotations

import warnings

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from hioc.errors import ConvergenceError, DivergenceError
from hioc.graph import Graph
from hioc.planning import kernels as K

__all__ = [
    "DIRECT_MAX_FILL",
    "DIRECT_MAX_FLOPS",
    "DIRECT_MAX_NODES",
    "DirectPlan",
    "DirectSolution",
    "direct_plan",
    "growth_lower_bound",
    "raise_divergence",
    "raise_too_close",
    "row_sum_bound",
    "solve_direct",
    "unit_bounds",
]

DIRECT_MAX_NODES = 150_000
"""Largest system the stalled solvers factor directly (besides the fill bounds below)."""

DIRECT_MAX_FILL = 4_000_000
"""Most entries of the factor ``L`` (``U`` has as many) a direct solve may build: about 100 MB for
``L + U`` with their indices. A 10,000-node 8-connected grid needs 1.3M; a 2,000-node 7-D k-NN
roadmap (k = 10) 0.93M, one of 20,000 nodes 63M (refused after counting 4M)."""

DIRECT_MAX_FLOPS = 2e9
"""Most multiply-adds (``sum_j |column j of L|^2``) a direct solve may spend: about a second."""

_ADVICE = (
    "Raise the costs (larger weights or a larger constant feature) or pass horizon=T to bound the "
    "path length."
)


def row_sum_bound(graph: Graph, costs: np.ndarray, goal: int, reach: np.ndarray) -> float:
    """``max_s sum_{e=(s,t)} exp(-c_e)`` over ``s, t`` in ``R`` minus the goal: an upper bound of rho.

    ``reach`` (N,) bool marks ``R``. Returns 0 when no such edge exists.
    """
    return unit_bounds(graph, costs, goal, reach, rounds=1)[0]


def unit_bounds(
    graph: Graph, costs: np.ndarray, goal: int, reach: np.ndarray, *, rounds: int
) -> tuple[float, float, int]:
    """Both bounds from ``x = 1`` on ``R`` in one compiled pass: ``(row_sum_bound, theta, |S|)``.

    ``theta, |S|`` are :func:`growth_lower_bound` of ``log_x = 0`` on ``R`` (``reach`` (N,) bool).
    """
    log_x = np.where(reach, 0.0, -np.inf)
    keep = np.empty(graph.n_nodes, dtype=np.bool_)
    first, theta, size = K.growth_rounds(
        graph.indptr, graph.heads, costs, goal, log_x, rounds, keep
    )
    return float(first), float(theta), int(size)


def growth_lower_bound(
    graph: Graph,
    costs: np.ndarray,
    goal: int,
    log_x: np.ndarray,
    *,
    rounds: int = 60,
) -> tuple[float, int]:
    """A proven lower bound of rho from a non-negative vector ``x = exp(log_x)`` (N,).

    Starts from ``S`` = the nodes with finite ``log_x`` (goal excluded) and repeatedly drops the nodes
    whose ratio ``(M_SS x)_s / x_s`` is below one. If a non-empty ``S`` survives, every ratio on it
    is at least ``theta >= 1`` and ``rho >= theta``. Returns ``(theta, |S|)``, or ``(0.0, 0)`` when
    ``S`` empties (no evidence either way) or does not settle within ``rounds``. Ratio terms are
    ``exp(-c_e + log x_t - log x_s)`` capped at ``e^700`` (a huge ratio is >= 1 anyway); one
    compiled pass a round over the out-edges of ``S`` (:func:`hioc.planning.kernels.growth_rounds`).
    """
    log_x = np.asarray(log_x, dtype=np.float64)
    keep = np.empty(graph.n_nodes, dtype=np.bool_)
    _, theta, size = K.growth_rounds(graph.indptr, graph.heads, costs, goal, log_x, rounds, keep)
    return float(theta), int(size)


@numba.njit(cache=True)
def _lu_fill(indptr, indices, budget):  # pragma: no cover - compiled
    """``(nnz(L), multiply-adds)`` of the LU without pivoting of a structurally symmetric matrix in
    its own order (CSR pattern ``indptr, indices``, both triangles), or ``(-1, 0)`` once ``nnz(L)``
    passes ``budget``. The elimination tree (Liu's algorithm with path compression), then every row
    of ``L`` as the union of the tree paths from its entries up to the row: ``O(nnz(L))`` steps."""
    n = indptr.size - 1
    parent = np.full(n, -1, np.int64)
    ancestor = np.full(n, -1, np.int64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            while j != -1 and j < i:
                nxt = ancestor[j]
                ancestor[j] = i
                if nxt == -1:
                    parent[j] = i
                j = nxt
    mark = np.full(n, -1, np.int64)
    column = np.ones(n, np.int64)  # the diagonal
    total = n
    for i in range(n):
        mark[i] = i
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            while j != -1 and j < i and mark[j] != i:
                mark[j] = i
                column[j] += 1
                total += 1
                j = parent[j]
        if total > budget:
            return -1, 0.0
    flops = 0.0
    for j in range(n):
        flops += float(column[j]) * float(column[j])
    return total, flops


class DirectPlan:
    """What a direct solve of an n x n system will build: the order ``perm`` (n,) it factors in,
    ``fill`` entries of ``L`` (as many in ``U``) and ``flops`` multiply-adds."""

    def __init__(self, perm: np.ndarray, fill: int, flops: float) -> None:
        self.perm, self.fill, self.flops = perm, fill, flops


def direct_plan(
    indptr: np.ndarray,
    cols: np.ndarray,
    *,
    max_fill: int = DIRECT_MAX_FILL,
    max_flops: float = DIRECT_MAX_FLOPS,
) -> DirectPlan | None:
    """The cost of factoring ``I - C`` (pattern ``indptr, cols``, n x n) before anything is factored.

    The order is reverse Cuthill-McKee on the pattern of ``A + A^T``; an LU without pivoting in a
    symmetric order has exactly the fill of the Cholesky factor of that pattern, which
    :func:`_lu_fill` counts, stopping once it passes ``max_fill``. Returns None where the factor
    would hold more than ``max_fill`` entries or cost more than ``max_flops`` (or n exceeds
    ``DIRECT_MAX_NODES``): the caller must not factor. Pivoting is not needed: ``I - C`` with
    ``rho(C) < 1`` is a non-singular M-matrix, on which elimination without pivoting is stable.
    """
    n = indptr.size - 1
    if n > DIRECT_MAX_NODES:
        return None
    pattern = sp.csr_matrix((np.ones(cols.size), cols, indptr), shape=(n, n))
    pattern = (pattern + pattern.T + sp.identity(n, format="csr")).tocsr()
    perm = reverse_cuthill_mckee(pattern, symmetric_mode=True).astype(np.int64)
    permuted = pattern[perm][:, perm].tocsr()
    fill, flops = _lu_fill(
        permuted.indptr.astype(np.int64), permuted.indices.astype(np.int64), int(max_fill)
    )
    if fill < 0 or flops > max_flops:
        return None
    return DirectPlan(perm, int(fill), float(flops))


class DirectSolution:
    """The result of :func:`solve_direct`: ``x`` (n,) or None, and how it came out.

    Attributes
    ----------
    x : array of float, shape (n,), or None
        None when the matrix is singular to working precision or the solve is not finite.
    correction : float
        Size of the last iterative-refinement correction (relative to ``|x|`` when ``relative``,
        else absolute): the estimated error of ``x``.
    backward_error : float
        Componentwise backward error ``max |r| / (|x| + |C| |x| + |rhs|)`` of the final ``x``.
    condition : float
        ``max_s ((I - C)^-1 |C| |x|)_s / |x_s|``: a relative error ``eps`` in every coefficient
        moves ``x`` by about ``eps * condition`` relative (computed when asked, else nan).
    refused : bool
        True where nothing was factored because the factor would be too large (see
        :func:`direct_plan`); ``x`` is then None.
    """

    def __init__(self, x: np.ndarray | None, correction: float, backward_error: float,
                 condition: float = np.nan, refused: bool = False) -> None:  # fmt: skip
        self.x = x
        self.correction = correction
        self.backward_error = backward_error
        self.condition = condition
        self.refused = refused


def solve_direct(
    indptr: np.ndarray,
    cols: np.ndarray,
    coef: np.ndarray,
    rhs: np.ndarray,
    *,
    relative: bool,
    refinements: int = 3,
    condition: bool = False,
    plan: DirectPlan | None = None,
) -> DirectSolution:
    """Solve ``x = rhs + C x`` (``C`` the CSR ``(indptr, cols, coef)``, n x n) by sparse LU.

    ``plan`` (default: :func:`direct_plan`) says the order and the size of the factor; where there
    is none the factor would be too large and nothing is built (``refused``). scipy's SuperLU then
    factors ``I - C`` once in the plan's order without pivoting (so the factor holds exactly
    ``plan.fill`` entries in each triangle); up to ``refinements`` steps of iterative refinement
    correct ``x`` with residuals computed from the non-negative ``C``. With ``condition`` one more
    solve measures how coefficient rounding moves ``x``.
    """
    n = indptr.size - 1
    if plan is None:
        plan = direct_plan(indptr, cols)
        if plan is None:
            return DirectSolution(None, np.inf, np.inf, refused=True)
    C = sp.csr_matrix((coef, cols, indptr), shape=(n, n))
    system = sp.identity(n, format="csr") - C
    perm = plan.perm
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", spla.MatrixRankWarning)
            factor = spla.splu(
                system[perm][:, perm].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )  # fmt: skip

        def solve(v: np.ndarray) -> np.ndarray:  # with the permuted factor, in the original ids
            out = np.empty(n)
            out[perm] = factor.solve(np.ascontiguousarray(v[perm]))
            return out

        x = solve(rhs)
    except (RuntimeError, MemoryError):
        return DirectSolution(None, np.inf, np.inf)
    if not np.all(np.isfinite(x)):
        return DirectSolution(None, np.inf, np.inf)
    correction = np.inf
    for _ in range(refinements):
        dx = solve(rhs - system @ x)
        if not np.all(np.isfinite(dx)):
            return DirectSolution(None, np.inf, np.inf)
        x += dx
        scale = np.maximum(np.abs(x), np.finfo(float).tiny) if relative else 1.0
        correction = float(np.max(np.abs(dx) / scale, initial=0.0))
        if correction <= 1e-14:
            break
    ax = np.abs(x)
    denominator = ax + C @ ax + np.abs(rhs)
    residual = np.abs(rhs - system @ x)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = np.where(denominator > 0, residual / denominator, 0.0)
    cond = np.nan
    if condition:
        w = np.abs(solve(C @ ax))
        with np.errstate(invalid="ignore", divide="ignore"):
            cond = float(np.max(np.where(ax > 0, w / ax, 0.0), initial=0.0))
    return DirectSolution(x, correction, float(ratios.max(initial=0.0)), cond)


def raise_divergence(how: str) -> None:
    """Raise DivergenceError: ``how`` says what proved the partition function infinite."""
    raise DivergenceError(
        "the MaxEnt partition function diverges for these costs: "
        + how
        + ", so the sum over the paths that loop is infinite. "
        + _ADVICE
    )


def raise_too_close(tol: float, rate: float, max_sweeps: int, why: str) -> None:
    """Raise ConvergenceError for a convergent (or undecided) system too slow to solve to tol."""
    if 0.0 < rate < 1.0:
        measured = (
            f"the sweeps contract at a rate of {rate:.6f} per sweep (1 - rate = {1 - rate:.3g})"
        )
    else:
        measured = f"the sweeps do not contract (rate {rate:.6f} per sweep over the last 10)"
    raise ConvergenceError(
        f"soft values too close to divergence to solve to tol={tol:g}: {measured}, too slow for "
        f"max_sweeps={max_sweeps}, and {why}. Raise max_sweeps or tol, raise the costs, or pass "
        "horizon=T."
    )
