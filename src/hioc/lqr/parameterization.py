"""Unconstrained parameter vectors for the cost matrices, positive definite by construction.

Expectation matching (paper 001) is a convex problem in ``(Theta, Theta_w, Theta_f)`` over the cone
of positive semi-definite matrices. hioc keeps every matrix positive definite with a
parameterisation instead of a projection, so that any unconstrained optimiser (L-BFGS of
:mod:`hioc.optim`, with its checkpoints) can run it:

- ``"full"``: ``M = L L^T`` with ``L`` lower triangular and ``L_ii = exp(l_ii)``: the log-Cholesky
  parameterisation; a one-to-one map onto the positive definite matrices. The vector holds, for
  each matrix in turn, its lower triangle row by row with the diagonal entries as logarithms.
- ``"diagonal"``: ``M = diag(exp(v))``: independent positive weights, far fewer parameters.

Both keep ``Theta``'s action block positive definite, so every iterate is a proper distribution.
The gradient is the chain rule of the matrix gradient ``G`` (symmetric):
``dNLL/dL = 2 tril(G L)``, times ``L_ii`` on the diagonal; ``dNLL/dv = diag(G) exp(v)``.
"""

from __future__ import annotations

import numpy as np

from hioc.errors import InvalidParameterError
from hioc.lqr.model import WaypointLQRParams

__all__ = ["STRUCTURES", "matrices_from_vector", "n_parameters", "vector_from_matrices"]

STRUCTURES = ("full", "diagonal")


def _sizes(n_joints: int) -> tuple[int, int, int]:
    return 4 * n_joints + 1, 3 * n_joints, 3 * n_joints


def _count(size: int, structure: str) -> int:
    return size * (size + 1) // 2 if structure == "full" else size


def n_parameters(n_joints: int, structure: str = "full") -> int:
    """Length of the parameter vector for ``n_joints`` joints."""
    if structure not in STRUCTURES:
        raise InvalidParameterError(f"structure must be one of {STRUCTURES}; got {structure!r}.")
    return sum(_count(s, structure) for s in _sizes(n_joints))


def n_joints_of(size: int, structure: str) -> int:
    """Invert :func:`n_parameters` (raise where no joint count gives ``size``)."""
    n = 1
    while n_parameters(n, structure) < size:
        n += 1
    if n_parameters(n, structure) != size:
        raise InvalidParameterError(
            f"a {structure!r} parameter vector of length {size} matches no number of joints."
        )
    return n


def _split(w: np.ndarray, n_joints: int, structure: str) -> list[np.ndarray]:
    out, i = [], 0
    for s in _sizes(n_joints):
        k = _count(s, structure)
        out.append(w[i : i + k])
        i += k
    return out


def _factor(v: np.ndarray, size: int, structure: str) -> np.ndarray:
    """The factor ``L`` (full) or the diagonal weights (diagonal) of one block."""
    if structure == "diagonal":
        return np.exp(v)
    L = np.zeros((size, size))
    rows, cols = np.tril_indices(size)
    L[rows, cols] = v
    L[np.diag_indices(size)] = np.exp(np.diag(L))
    return L


def _scales(scales, n_joints):
    if scales is None:
        return tuple(np.ones(s) for s in _sizes(n_joints))
    out = tuple(np.asarray(x, dtype=np.float64) for x in scales)
    for c, s in zip(out, _sizes(n_joints), strict=True):
        if c.shape not in ((s,), (s, s)):
            raise InvalidParameterError(
                f"units of a {s}-square matrix must be a vector ({s},) or a matrix ({s}, {s}); "
                f"got shape {c.shape}."
            )
    return out


def _outer(c: np.ndarray, core: np.ndarray) -> np.ndarray:
    """``U^T core U``: ``diag(c) core diag(c)`` for a vector ``c``, ``c^T core c`` for a matrix."""
    if c.ndim == 1:
        return c[:, None] * core * c[None, :]
    return c.T @ core @ c


def _inner(c: np.ndarray, G: np.ndarray) -> np.ndarray:
    """The gradient in the core from the gradient in the matrix: ``U G U^T``."""
    if c.ndim == 1:
        return c[:, None] * G * c[None, :]
    return c @ G @ c.T


def matrices_from_vector(
    w: np.ndarray, n_joints: int, structure: str = "full", scales: tuple | None = None
) -> WaypointLQRParams:
    """``theta, theta_w, theta_f`` from the unconstrained vector ``w``.

    ``scales`` (three units, default ones) sets the units of the blocks: a positive vector ``c``
    gives ``M = diag(c) L L^T diag(c)`` (``w = 0`` is ``M = diag(c^2)``), an invertible matrix ``U``
    gives ``M = U^T L L^T U`` (``w = 0`` is ``M = U^T U``; :func:`whitening_units`).
    """
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (n_parameters(n_joints, structure),):
        raise InvalidParameterError(
            f"the parameter vector must have shape ({n_parameters(n_joints, structure)},) for "
            f"{n_joints} joints ({structure!r}); got {w.shape}."
        )
    mats = []
    blocks = zip(
        _split(w, n_joints, structure), _sizes(n_joints), _scales(scales, n_joints), strict=True
    )
    for v, s, c in blocks:
        f = _factor(v, s, structure)
        core = np.diag(f) if structure == "diagonal" else f @ f.T
        mats.append(_outer(c, core))
    return WaypointLQRParams(*mats)


def vector_from_matrices(
    params: WaypointLQRParams, structure: str = "full", scales: tuple | None = None
) -> np.ndarray:
    """The vector of positive definite ``params`` (inverse of :func:`matrices_from_vector`);
    for ``"diagonal"`` only the diagonals are read."""
    parts = []
    names = ("theta", "theta_w", "theta_f")
    for name, c in zip(names, _scales(scales, params.n_joints), strict=True):
        M = getattr(params, name)
        if c.ndim == 1:
            M = M / c[:, None] / c[None, :]
        else:
            ci = np.linalg.inv(c)
            M = ci.T @ M @ ci
            M = 0.5 * (M + M.T)
        if structure == "diagonal":
            d = np.diag(M)
            if np.any(d <= 0):
                raise InvalidParameterError(f"{name} needs a positive diagonal; got min {d.min()}.")
            parts.append(np.log(d))
            continue
        try:
            L = np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            raise InvalidParameterError(
                f"{name} must be positive definite to be written as L L^T; add a multiple of the "
                "identity."
            ) from None
        L = L.copy()
        L[np.diag_indices(L.shape[0])] = np.log(np.diag(L))
        parts.append(L[np.tril_indices(L.shape[0])])
    return np.concatenate(parts)


def vector_gradient(
    w: np.ndarray,
    grads: tuple[np.ndarray, ...],
    n_joints: int,
    structure: str = "full",
    scales: tuple | None = None,
) -> np.ndarray:
    """Chain rule: the gradient in ``w`` from the symmetric matrix gradients ``(G, G_w, G_f)``."""
    out = []
    blocks = zip(
        _split(w, n_joints, structure), _sizes(n_joints), grads, _scales(scales, n_joints),
        strict=True,
    )  # fmt: skip
    for v, s, G, c in blocks:
        G = _inner(c, G)
        f = _factor(v, s, structure)
        if structure == "diagonal":
            out.append(np.diag(G) * f)
            continue
        dL = 2.0 * np.tril(G @ f)
        dL[np.diag_indices(s)] *= np.diag(f)
        out.append(dL[np.tril_indices(s)])
    return np.concatenate(out)


def log_diagonal_mask(n_joints: int, structure: str = "full") -> np.ndarray:
    """Which entries of the vector are log-diagonal entries (all of them for ``"diagonal"``)."""
    parts = []
    for s in _sizes(n_joints):
        if structure == "diagonal":
            parts.append(np.ones(s, dtype=bool))
        else:
            rows, cols = np.tril_indices(s)
            parts.append(rows == cols)
    return np.concatenate(parts)
