"""Covariant trajectory optimisation (CHOMP's update, paper 002 Sec. 3.2), batched over trajectories.

A trajectory is ``n`` free waypoints ``xi = [xi_1, ..., xi_n]`` (each a joint vector of ``dof``
angles) between a fixed start ``xi_0`` and goal ``xi_{n+1}``, at times ``t_j = j dt`` with
``dt = 1 / (n + 1)`` (the motion takes unit time). The smoothness cost is the integral of the squared
acceleration, discretised by second differences at the free waypoints:

    U_smooth(xi) = (dt / 2) sum_{j=1..n} || (xi_{j-1} - 2 xi_j + xi_{j+1}) / dt^2 ||^2
                 = (1 / 2) xi^T A xi + xi^T b + c,     A = K^T K / dt^3,

with ``K`` the (n, n) tridiagonal matrix of rows ``(1, -2, 1)`` and ``b`` collecting the fixed
endpoints. ``A`` is symmetric positive definite and pentadiagonal; it is stored in LAPACK's upper
banded form, factored once by :func:`scipy.linalg.cholesky_banded`, and ``A^-1`` is applied with
:func:`scipy.linalg.cho_solve_banded` (never a dense inverse). Scaling by ``dt`` makes the metric
the discretisation of a continuous one, so step sizes mean the same for any ``n``.

The covariant update (Zucker et al. 2013; paper 002, after Eq. 5) is

    xi <- Proj( xi - (1 / lambda) A^-1 grad U(xi) ),   U = eta U_smooth + sum_i c(xi_i),

where ``c`` is any per-waypoint cost (:class:`WaypointCost`). ``Proj`` clips every joint into its
limits: the Euclidean projection on the box of limits, which keeps every iterate feasible (CHOMP's
own variant projects in the ``A`` metric; the clip is simpler and exact on the box, at the price of
a small kink where a limit becomes active).

Time scale. The paper gives ``eta`` and ``1 / lambda`` but not the time unit of the metric, and the
unit decides how far a per-waypoint cost can bend the trajectory against ``eta U_smooth``: ``A``
scales as ``T^-3``, so ``A^-1 grad c`` (the step) as ``T^3``. With ``T = 1`` and CHOMP's unit
weights the smoothness term wins and a trajectory through a 8 cm box moves by 8 mm in 200
iterations; with ``T = 5`` (:data:`hioc.trajopt.obstacles.CHOMP_DURATION`) it clears the box
(tests/test_trajopt.py). LTO keeps ``T = 1``: its learned gradients are larger (a weight difference
across a bin), and at ``T = 5`` the aggressive set overshoots and raises the objective.
Both LTO parameter sets have ``eta / lambda = 0.1`` (the smoothness part of the step removes 10 % of
the deviation from the smooth optimum each iteration, whatever ``T``), so ``T`` only sets how strong
the learned cost is relative to smoothness.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.linalg

from hioc._validation import as_float_array, check_param
from hioc.errors import InvalidParameterError

__all__ = [
    "DEFAULT_DURATION",
    "AccelerationMetric",
    "TrajOptResult",
    "WaypointCost",
    "covariant_descent",
    "full_trajectory",
    "smooth_perturbations",
    "straight_line",
]


DEFAULT_DURATION = 1.0
"""Default time ``T`` of a motion (module docstring, "Time scale"); CHOMP uses 5."""


class WaypointCost(Protocol):
    """A cost summed over waypoints: ``cost(q) -> (values, gradients)``.

    ``q`` has shape (B, n, dof); ``values`` (B, n) is the cost of every waypoint and ``gradients``
    (B, n, dof) its gradient with respect to that waypoint's joints.
    """

    def __call__(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class AccelerationMetric:
    """The finite-difference acceleration metric ``A = K^T K / dt^3`` of ``n`` free waypoints.

    Parameters
    ----------
    n_waypoints : int
        Free waypoints ``n`` (>= 1); the start and goal are extra and fixed.
    duration : float
        Time ``T`` of the whole motion, ``dt = T / (n + 1)`` (module docstring).

    Attributes
    ----------
    banded : array of float, shape (3, n)
        ``A`` in LAPACK's upper banded form (row 2 the diagonal, rows 1 and 0 the super-diagonals).
    cholesky : array of float, shape (3, n)
        Its banded Cholesky factor (:func:`scipy.linalg.cholesky_banded`).
    """

    def __init__(self, n_waypoints: int, duration: float = DEFAULT_DURATION) -> None:
        check_param("AccelerationMetric", "n_waypoints", n_waypoints, int, 1, None, closed="left")
        check_param("AccelerationMetric", "duration", duration, float, 0.0, None)
        n = int(n_waypoints)
        self.n_waypoints = n
        self.duration = float(duration)
        self.dt = self.duration / (n + 1)
        scale = 1.0 / self.dt**3
        # K^T K for K = tridiag(1, -2, 1): diagonal 6 (5 at both ends), then -4, then 1.
        ab = np.zeros((3, n))
        ab[2] = 6.0
        ab[2, 0] = ab[2, -1] = 5.0 if n > 1 else 4.0
        ab[1, 1:] = -4.0
        ab[0, 2:] = 1.0
        self.banded = ab * scale
        self.cholesky = scipy.linalg.cholesky_banded(self.banded)

    def dense(self) -> np.ndarray:
        """``A`` as a dense (n, n) array (tests and small n only)."""
        n = self.n_waypoints
        out = np.zeros((n, n))
        for k in range(3):
            off = 2 - k
            idx = np.arange(off, n)
            out[idx - off, idx] = self.banded[k, off:]
            out[idx, idx - off] = self.banded[k, off:]
        return out

    def accelerations(self, xi: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Second differences over ``dt^2`` at the free waypoints, shape (B, n, dof)."""
        full = full_trajectory(xi, start, goal)
        return (full[:, :-2] - 2.0 * full[:, 1:-1] + full[:, 2:]) / self.dt**2

    def smoothness(
        self, xi: np.ndarray, start: np.ndarray, goal: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``U_smooth`` (B,) and its gradient ``A xi + b`` (B, n, dof)."""
        acc = self.accelerations(xi, start, goal)
        value = 0.5 * self.dt * np.sum(acc**2, axis=(1, 2))
        # d/dxi_j of (dt/2) sum ||a||^2 is (K^T a)_j / dt: K is symmetric, so a second difference
        # of a (padded with zeros), over dt.
        pad = np.zeros((acc.shape[0], 1, acc.shape[2]))
        ap = np.concatenate([pad, acc, pad], axis=1)
        grad = (ap[:, :-2] - 2.0 * ap[:, 1:-1] + ap[:, 2:]) / self.dt
        return value, grad

    def apply(self, x: np.ndarray) -> np.ndarray:
        """``A x`` for x of shape (B, n, dof) (banded product)."""
        ab = self.banded
        out = ab[2][None, :, None] * x
        for k, off in ((1, 1), (0, 2)):
            if off >= self.n_waypoints:
                continue
            band = ab[k, off:][None, :, None]
            out[:, :-off] += band * x[:, off:]
            out[:, off:] += band * x[:, :-off]
        return out

    def solve(self, g: np.ndarray) -> np.ndarray:
        """``A^-1 g`` for g of shape (B, n, dof), by the banded Cholesky factor."""
        b, n, d = g.shape
        rhs = np.moveaxis(g, 1, 0).reshape(n, b * d)
        sol = scipy.linalg.cho_solve_banded((self.cholesky, False), rhs, check_finite=False)
        return np.moveaxis(sol.reshape(n, b, d), 0, 1)


def full_trajectory(xi: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The waypoints with the start and goal attached, shape (B, n + 2, dof)."""
    b, _, d = xi.shape
    s = np.broadcast_to(np.asarray(start, dtype=float).reshape(-1, d), (b, d))
    g = np.broadcast_to(np.asarray(goal, dtype=float).reshape(-1, d), (b, d))
    return np.concatenate([s[:, None], xi, g[:, None]], axis=1)


def straight_line(start: object, goal: object, n_waypoints: int) -> np.ndarray:
    """The ``n_waypoints`` free waypoints of the joint-space straight line, shape (1, n, dof)."""
    check_param("straight_line", "n_waypoints", n_waypoints, int, 1, None, closed="left")
    s = as_float_array(start, "start", "(dof,)").ravel()
    g = as_float_array(goal, "goal", "(dof,)").ravel()
    t = np.arange(1, n_waypoints + 1) / (n_waypoints + 1)
    return (s + t[:, None] * (g - s))[None]


def smooth_perturbations(
    start: object,
    goal: object,
    n_waypoints: int,
    n_samples: int,
    *,
    scale: float = 0.3,
    rng: np.random.Generator,
    lower: object = None,
    upper: object = None,
) -> np.ndarray:
    """Random smooth trajectories around the straight line (LTO + random and CHOMP's starts).

    Every joint's deviation is Gaussian with covariance proportional to ``A^-1`` (smooth, zero at
    the fixed ends: ``x = U^-1 z`` for ``A = U^T U`` and white ``z``), scaled so that the largest
    marginal standard deviation (mid-way) is ``scale`` radians; then clipped into the limits.

    Returns
    -------
    array of float, shape (n_samples, n_waypoints, dof)
    """
    check_param("smooth_perturbations", "n_samples", n_samples, int, 1, None, closed="left")
    check_param("smooth_perturbations", "scale", scale, float, 0.0, None, closed="left")
    if not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            f"rng must be a numpy.random.Generator; got {rng!r}. Pass numpy.random.default_rng(seed)."
        )
    line = straight_line(start, goal, n_waypoints)
    d = line.shape[2]
    metric = AccelerationMetric(n_waypoints)
    sd = np.sqrt(np.diag(metric.solve(np.eye(n_waypoints)[None])[0]))
    z = rng.normal(size=(n_waypoints, n_samples * d))
    x = scipy.linalg.solve_banded((0, 2), metric.cholesky, z, check_finite=False)
    dev = np.moveaxis(x.reshape(n_waypoints, n_samples, d), 0, 1) * (scale / sd.max())
    lo = -np.inf if lower is None else as_float_array(lower, "lower", f"({d},)")
    hi = np.inf if upper is None else as_float_array(upper, "upper", f"({d},)")
    return np.clip(line + dev, lo, hi)


@dataclass(frozen=True)
class TrajOptResult:
    """What :func:`covariant_descent` returns.

    Attributes
    ----------
    trajectories : array of float, shape (B, n, dof)
        Final free waypoints (inside the joint limits).
    objective : array of float, shape (n_iterations + 1, B)
        ``U = eta U_smooth + sum_i c(xi_i)`` of every iterate, the initial one first.
    smoothness : array of float, shape (n_iterations + 1, B)
        ``U_smooth`` of every iterate (without ``eta``).
    start, goal : array of float, shape (B, dof)
    """

    trajectories: np.ndarray
    objective: np.ndarray
    smoothness: np.ndarray
    start: np.ndarray
    goal: np.ndarray

    def full(self) -> np.ndarray:
        """The final trajectories with start and goal, shape (B, n + 2, dof)."""
        return full_trajectory(self.trajectories, self.start, self.goal)


def _check_problem(
    xi0: object, start: object, goal: object, lower: object, upper: object
) -> tuple[np.ndarray, ...]:
    xi = as_float_array(xi0, "xi0", "(B, n, dof)")
    if xi.ndim == 2:
        xi = xi[None]
    if xi.ndim != 3 or xi.shape[1] < 1 or xi.shape[2] < 1:
        raise InvalidParameterError(
            f"xi0 must hold the free waypoints, shape (B, n, dof) or (n, dof); got shape "
            f"{np.shape(xi0)}."
        )
    b, _, d = xi.shape
    ends = []
    for name, v in (("start", start), ("goal", goal)):
        arr = as_float_array(v, name, f"({d},) or ({b}, {d})")
        if arr.ndim == 1:
            arr = arr[None]
        if arr.shape not in ((1, d), (b, d)):
            raise InvalidParameterError(
                f"{name} must have shape ({d},) or ({b}, {d}) to match xi0; got {np.shape(v)}."
            )
        ends.append(np.broadcast_to(arr, (b, d)).copy())
    lims = []
    for name, v, fill in (("lower", lower, -np.inf), ("upper", upper, np.inf)):
        arr = np.full(d, fill) if v is None else as_float_array(v, name, f"({d},)").ravel()
        if arr.shape != (d,):
            raise InvalidParameterError(f"{name} must have shape ({d},); got {np.shape(v)}.")
        lims.append(arr)
    lo, hi = lims
    if np.any(lo >= hi):
        raise InvalidParameterError("joint limits need lower < upper for every joint.")
    for name, arr in (("xi0", xi), ("start", ends[0]), ("goal", ends[1])):
        if not np.all(np.isfinite(arr)):
            raise InvalidParameterError(f"{name} holds NaN or inf; give finite joint angles.")
        if np.any(arr < lo) or np.any(arr > hi):
            raise InvalidParameterError(
                f"{name} leaves the joint limits; clip it into [lower, upper] first."
            )
    return xi.copy(), ends[0], ends[1], lo, hi


def covariant_descent(
    xi0: object,
    start: object,
    goal: object,
    cost: WaypointCost | None,
    *,
    eta: float = 1.0,
    step: float = 0.005,
    n_iterations: int = 100,
    lower: object = None,
    upper: object = None,
    duration: float = DEFAULT_DURATION,
    callback: Callable[[int, np.ndarray], None] | None = None,
) -> TrajOptResult:
    """Minimise ``eta U_smooth + sum_i cost(xi_i)`` by the covariant update, for B trajectories.

    Parameters
    ----------
    xi0 : array_like, shape (B, n, dof) or (n, dof)
        Initial free waypoints, inside the limits.
    start, goal : array_like, shape (dof,) or (B, dof)
        Fixed endpoints.
    cost : WaypointCost or None
        Per-waypoint cost and gradient; None for smoothness alone.
    eta : float
        Weight of the smoothness cost (paper 002: 10 or 4 for LTO, 1 for CHOMP).
    step : float
        ``1 / lambda`` (paper 002: 0.01 or 0.025 for LTO, 0.005 for CHOMP).
    n_iterations : int
    lower, upper : array_like, shape (dof,), optional
        Joint limits; every iterate is clipped into them (module docstring).
    duration : float
        Time of the motion, which scales the metric: ``A`` goes as ``duration^-3`` (module
        docstring).
    callback : callable, optional
        ``callback(iteration, xi)`` after every update.

    Returns
    -------
    TrajOptResult
    """
    check_param("covariant_descent", "eta", eta, float, 0.0, None, closed="left")
    check_param("covariant_descent", "step", step, float, 0.0, None)
    check_param("covariant_descent", "n_iterations", n_iterations, int, 0, None, closed="left")
    xi, s, g, lo, hi = _check_problem(xi0, start, goal, lower, upper)
    metric = AccelerationMetric(xi.shape[1], duration)

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        smooth, grad = metric.smoothness(x, s, g)
        total = eta * smooth
        grad = eta * grad
        if cost is not None:
            values, cgrad = cost(x)
            total = total + values.sum(axis=1)
            grad = grad + cgrad
        return total, smooth, grad

    objective = np.empty((n_iterations + 1, xi.shape[0]))
    smoothness = np.empty_like(objective)
    objective[0], smoothness[0], grad = evaluate(xi)
    for it in range(n_iterations):
        xi = np.clip(xi - step * metric.solve(grad), lo, hi)
        if callback is not None:
            callback(it, xi)
        objective[it + 1], smoothness[it + 1], grad = evaluate(xi)
    return TrajOptResult(xi, objective, smoothness, s, g)
