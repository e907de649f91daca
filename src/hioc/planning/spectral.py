"""The undecided case without a factorisation: a Perron vector estimate and a certified Krylov solve.

Where the sweeps stall, no cheap certificate says ``rho(C) < 1`` and the LU of ``I - C`` would be too
large (:func:`hioc.planning.divergence.direct_plan`), two facts about the non-negative ``C`` decide:

* **Divergence**: the pruned Collatz-Wielandt lower bound of
  :func:`hioc.planning.divergence.growth_lower_bound` from an estimate of the Perron vector
  (:func:`perron_estimate`: ARPACK's Arnoldi iteration, a few hundred matrix-vector products)
  proves ``rho >= 1`` where it reaches one; the closer the estimate, the closer the bound to ``rho``.
* **Convergence, with an error bound**: take any ``w > 0`` with ``(I - C) w >= (1 - a) 1``, ``a < 1``
  (an approximate solution of ``(I - C) w = 1``, residual below ``a`` everywhere). Then
  ``C w < w``, so ``rho(C) < 1`` (Collatz-Wielandt), and ``(I - C)^-1 1 <= w / (1 - a)`` (as
  ``(I - C)^-1 = sum_k C^k >= 0``). For any ``z`` with residual ``r = rhs + C z - z`` the solution
  ``z*`` of ``z = rhs + C z`` then satisfies, entry by entry,
  ``|z* - z| = |(I - C)^-1 r| <= max|r| (I - C)^-1 1 <= max|r| w / (1 - a)``: a proven bound on
  the relative error of every entry (:func:`certified_solve`).

Both solves are restarted GMRES (its 2-norm residual bounds the largest one). Everything costs a
bounded number of passes over the edges and ``O(n)`` memory per Krylov vector: no fill-in.
"""

from __future__ import annotations

import contextlib

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["certified_solve", "perron_estimate"]

ARNOLDI_VECTORS = 20
"""Krylov basis size of the Perron vector estimate (ARPACK's ``ncv``)."""

ARNOLDI_RESTARTS = 300
"""Most ARPACK restarts (each about ``ARNOLDI_VECTORS`` products)."""

DENSE_MAX = 300
"""Systems up to this size take their Perron vector from dense linear algebra."""

GMRES_RESTART = 50
GMRES_MAX_RESTARTS = 40
"""Restarted GMRES: ``GMRES_RESTART`` products per cycle, at most ``GMRES_MAX_RESTARTS`` cycles."""


def _one_blas_thread():
    """BLAS on one thread where threadpoolctl is installed: the Krylov bases are tall and thin, and
    OpenBLAS threads spinning on a busy 2-core machine made a 20,000-node GMRES 100x slower."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scipy's usual installs
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def perron_estimate(C: sp.csr_matrix) -> tuple[np.ndarray, float]:
    """An estimate of the Perron vector (n,) of the non-negative ``C`` (n x n CSR), and of ``rho``.

    ARPACK's eigenvalue of largest real part (for a non-negative matrix that is ``rho``; dense
    ``numpy.linalg.eig`` up to ``DENSE_MAX``), its vector's absolute value scaled to max 1, and
    one power step (any non-negative vector gives a valid lower bound; the step sharpens the small
    entries). Zeros and ``nan`` where no estimate converged.
    """
    n = C.shape[0]
    estimate, vec = np.nan, None
    with _one_blas_thread():
        if n <= DENSE_MAX:
            vals, vecs = np.linalg.eig(C.toarray())
            i = int(np.argmax(vals.real))
            estimate, vec = float(vals[i].real), vecs[:, i]
        else:
            try:
                vals, vecs = spla.eigs(
                    C, k=1, which="LR", ncv=min(ARNOLDI_VECTORS, n - 1), tol=1e-12,
                    maxiter=ARNOLDI_RESTARTS, v0=np.full(n, 1.0 / np.sqrt(n)),
                )  # fmt: skip
                estimate, vec = float(vals[0].real), vecs[:, 0]
            except spla.ArpackNoConvergence as exc:
                if exc.eigenvectors is not None and exc.eigenvectors.shape[1]:
                    estimate, vec = float(exc.eigenvalues[0].real), exc.eigenvectors[:, 0]
            except spla.ArpackError:
                vec = None
    perron = np.zeros(n) if vec is None else np.abs(np.real(vec))
    if perron.max(initial=0.0) > 0:
        perron = perron / perron.max()
        stepped = C @ perron
        if stepped.max(initial=0.0) > 0:
            perron = np.maximum(perron, stepped / stepped.max())
    return perron, estimate


def _gmres(A, b: np.ndarray, x0: np.ndarray, atol: float) -> np.ndarray:
    x, _info = spla.gmres(
        A, b, x0=x0, rtol=0.0, atol=max(atol, 1e-300), restart=GMRES_RESTART,
        maxiter=GMRES_MAX_RESTARTS,
    )  # fmt: skip
    return x


def _residual(C: sp.csr_matrix, rhs: np.ndarray, z: np.ndarray) -> float:
    """``max |rhs + C z - z|``, rounded up by the rounding error of computing it."""
    eps = np.finfo(float).eps
    cz = C @ z
    fuzz = 4.0 * eps * (np.abs(z) + C @ np.abs(z) + np.abs(rhs))
    return float(np.max(np.abs(rhs + cz - z) + fuzz, initial=0.0))


def certified_solve(
    C: sp.csr_matrix, rhs: np.ndarray, tol: float, z0: np.ndarray
) -> tuple[np.ndarray | None, np.ndarray | None, float]:
    """Solve ``z = rhs + C z`` (n,) with a proven bound on the relative error of every entry.

    Returns ``(z, w, bound)``: ``|z*_s - z_s| <= bound z_s`` for every ``s``, where ``w`` (n,) is
    the certificate of the module docstring (``(I - C)^-1 1 <= w``, so ``rho(C) < 1``). Where no
    certificate is found (GMRES cannot bring the residual of ``(I - C) w = 1`` below one half, or
    ``w`` is not positive: ``rho`` near or above one) returns ``(None, None, inf)``. GMRES on ``z``
    (from ``z0``) stops once the bound is below ``tol / 2`` or after three checks.
    """
    n = rhs.size
    A = sp.identity(n, format="csr") - C
    ones = np.ones(n)
    with _one_blas_thread():
        w = _gmres(A, ones, ones, 1e-3)
        a = _residual(C, ones, w)
        if not (a < 0.5 and np.all(w > 0)):
            return None, None, np.inf
        w = w / (1.0 - a)  # (I - C)^-1 1 <= w from now on
        z = z0.astype(np.float64).copy()

        def bound_of(z: np.ndarray) -> float:
            if not np.all(z > 0):
                return np.inf
            return _residual(C, rhs, z) * float(np.max(w / z))

        bound = bound_of(z)
        for _ in range(3):  # GMRES's own residual can drift from the true one: check, then resume
            if bound <= 0.5 * tol:
                break
            spread = float(np.max(w / z)) if np.all(z > 0) else float(np.max(w))
            trial = _gmres(A, rhs, z, 0.25 * tol / spread)
            new = bound_of(trial)
            if not new < bound:
                break
            z, bound = trial, new
    return z, w, bound
