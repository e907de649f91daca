"""Waypoint-based MaxEnt inverse LQR (paper 001): learn ``Theta, Theta_w, Theta_f`` from trajectories.

The model is :mod:`hioc.lqr`: ``p(traj | problem) = exp(-E(traj)) / Z(problem)`` with ``E`` linear
in the three cost matrices, ``E = <Theta, S> + <Theta_w, S_w> + <Theta_f, S_f>`` (the sufficient
statistics of :func:`hioc.lqr.demo_statistics`). The mean negative log-likelihood

    NLL = (1/N) sum_i [E_i + log Z(problem_i)]

is convex in the matrices, and its gradient is the paper's expectation matching:

    dNLL/dTheta = (1/N) sum_i (S_i - E_model[S | problem_i])      (and so for Theta_w, Theta_f)

with the model expectations from one soft Riccati pass and one forward pass per distinct problem
(:meth:`hioc.lqr.TrajectoryGaussian.expected_statistics`). The matrices stay positive definite
through the log-Cholesky parameterisation of :mod:`hioc.lqr.parameterization` (or diagonal
log-weights), in units set by the demonstrations: ``M = diag(c) L L^T diag(c)`` with
``c_i = 1 / sqrt(2 b sigma_i^2)``, ``sigma_i^2`` the demonstrations' second moment of the entry
(``b = 4`` for ``Theta``, 1 for the deviations), so ``weights_ = 0`` is a moment-matched diagonal
cost and the weights are O(1). ``l2`` pulls the weights towards that diagonal cost; the
log-diagonal entries are bounded by ``+-log_bound`` (a deviation that the demonstrations never
show, e.g. from the goal at the last step, would otherwise drive its weight to infinity).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from hioc._io import check_saved_array, check_saved_value
from hioc._validation import InstanceOf, Interval, Options
from hioc.errors import InvalidDemonstrationError, InvalidParameterError, ModelFileError
from hioc.estimators.base import Estimator, EstimatorCallback
from hioc.lqr.model import WaypointDemonstration, WaypointLQRParams, WaypointProblem
from hioc.lqr.parameterization import (
    STRUCTURES,
    log_diagonal_mask,
    matrices_from_vector,
    n_parameters,
    vector_gradient,
)
from hioc.lqr.riccati import (
    ImproperDistributionError,
    TrajectoryGaussian,
    demo_statistics,
    trajectory_distribution,
)
from hioc.optim import lbfgs

__all__ = [
    "WaypointLQR",
    "demonstration_scales",
    "moment_residual",
    "never_varying",
    "waypoint_lqr_objective",
    "whitening_units",
]


def _demos(demos: Any, owner: str) -> list[WaypointDemonstration]:
    if isinstance(demos, WaypointDemonstration):
        demos = [demos]
    if demos is None or isinstance(demos, str | bytes) or not hasattr(demos, "__iter__"):
        raise InvalidDemonstrationError(
            f"{owner} takes a sequence of hioc.lqr.WaypointDemonstration; got "
            f"{type(demos).__name__}."
        )
    demos = list(demos)
    if not demos:
        raise InvalidDemonstrationError(f"{owner} needs at least one WaypointDemonstration.")
    for i, d in enumerate(demos):
        if not isinstance(d, WaypointDemonstration):
            raise InvalidDemonstrationError(
                f"demonstration {i} is a {type(d).__name__}, not a hioc.lqr.WaypointDemonstration"
                "; wrap it as WaypointDemonstration(problem, trajectory)."
            )
    n = demos[0].problem.n_joints
    for i, d in enumerate(demos):
        if d.problem.n_joints != n:
            raise InvalidDemonstrationError(
                f"every demonstration must have the same number of joints; demonstration 0 has "
                f"{n}, demonstration {i} has {d.problem.n_joints}."
            )
    return demos


def _groups(demos: list[WaypointDemonstration]) -> list[tuple[WaypointProblem, int, tuple]]:
    """Demonstrations by problem: (problem, count, summed statistics)."""
    table: dict[int, list] = {}
    for d in demos:
        stats = demo_statistics(d.problem, d.trajectory)
        entry = table.setdefault(id(d.problem), [d.problem, 0, [np.zeros_like(s) for s in stats]])
        entry[1] += 1
        for acc, s in zip(entry[2], stats, strict=True):
            acc += s
    return [(p, c, tuple(s)) for p, c, s in table.values()]


def _second_moments(demos: list[WaypointDemonstration]) -> tuple[np.ndarray, ...]:
    """The demonstrations' mean second-moment matrices of ``[a; s]`` (per step), of the waypoint
    deviations (per waypoint) and of the final deviation (per demonstration), with the per-entry
    floors of :func:`demonstration_scales`."""
    n = demos[0].problem.n_joints
    sx, sw, sf = np.zeros((4 * n + 1,) * 2), np.zeros((3 * n,) * 2), np.zeros((3 * n,) * 2)
    nx = nw = 0
    for d in demos:
        s_theta, s_w, s_f = demo_statistics(d.problem, d.trajectory)
        sx += s_theta
        sw += s_w
        sf += s_f
        nx += d.problem.horizon
        nw += d.problem.times.size
    sx /= nx
    state = np.diag(sx)[n : 4 * n]
    sw = sw / nw if nw else sx[n : 4 * n, n : 4 * n].copy()
    sf /= len(demos)
    floor_x = np.full(4 * n + 1, 1e-12)
    floor_dev = np.maximum(1e-6 * state, 1e-12)
    return (sx, floor_x), (sw, floor_dev), (sf, floor_dev)


def demonstration_scales(demos: Sequence[WaypointDemonstration]) -> tuple[np.ndarray, ...]:
    """Units of the three matrices from the demonstrations' second moments (see the module doc).

    The second moment of an entry that never varies (a deviation always zero) is floored at
    1e-6 times that of the matching state entry (1e-12 at least).
    """
    demos = _demos(demos, "demonstration_scales")
    out = []
    for (second, floor), b in zip(_second_moments(demos), (4.0, 1.0, 1.0), strict=True):
        out.append(1.0 / np.sqrt(2.0 * b * np.maximum(np.diag(second), floor)))
    return tuple(out)


def whitening_units(demos: Sequence[WaypointDemonstration]) -> tuple[np.ndarray, ...]:
    """Whitening units ``U`` of the three matrices: ``U^T U = Sigma^-1 / (2 b)``.

    ``Sigma`` is the demonstrations' second-moment matrix of the block's vector (``[a; s]``, the
    waypoint deviation, the final deviation), its diagonal floored as in
    :func:`demonstration_scales` and its correlation matrix ridged by 1e-6 (a direction the data never
    vary, e.g. velocity = acceleration at step 1 from rest, gets that variance). In
    these units ``weights_ = 0`` is the Gaussian cost that matches the demonstrations' second
    moments per step, and the statistics of the demonstrations have unit second moments, so the
    Hessian of the NLL is far better conditioned than in diagonal units: ``a_t = phi_{t+1}`` and
    ``phi_t`` are correlated to within a velocity step, a near-collinearity that diagonal units
    leave to the optimiser.
    """
    from scipy.linalg import solve_triangular

    demos = _demos(demos, "whitening_units")
    out = []
    for (second, floor), b in zip(_second_moments(demos), (4.0, 1.0, 1.0), strict=True):
        sd = np.sqrt(np.maximum(np.diag(second), floor))
        corr = second / sd[:, None] / sd[None, :]
        corr = 0.5 * (corr + corr.T)
        corr[np.diag_indices(sd.size)] = 1.0 + 1e-6  # floored entries: variance floor, uncorrelated
        chol = np.linalg.cholesky(corr)
        inv = solve_triangular(chol, np.eye(sd.size), lower=True)
        out.append(inv / sd[None, :] / np.sqrt(2.0 * b))
    return tuple(out)


def never_varying(demos: Sequence[WaypointDemonstration], structure: str = "full") -> np.ndarray:
    """Which log-diagonal weights belong to entries the demonstrations never vary (mask over the
    parameter vector): a deviation that is always zero, e.g. the final joint angles when the
    goal is the demonstration's last point.

    The likelihood grows without bound as such an entry's weight grows (the model's density there
    concentrates on the one value seen), so its constrained optimum is the upper bound of the
    log-diagonal; :class:`WaypointLQR` holds it there instead of leaving it to the optimiser.
    """
    demos = _demos(demos, "never_varying")
    n = demos[0].problem.n_joints
    parts = []
    for (second, floor), size in zip(
        _second_moments(demos), (4 * n + 1, 3 * n, 3 * n), strict=True
    ):
        flat = np.diag(second) <= floor
        if structure == "diagonal":
            parts.append(flat)
            continue
        rows, cols = np.tril_indices(size)
        parts.append((rows == cols) & flat[rows])
    return np.concatenate(parts)


def _objective(w, groups, n, structure, scales, l2):
    params = matrices_from_vector(w, n, structure, scales)
    total = sum(c for _, c, _ in groups)
    nll = 0.0
    grads = [np.zeros_like(m) for m in (params.theta, params.theta_w, params.theta_f)]
    mats = (params.theta, params.theta_w, params.theta_f)
    for problem, count, stats in groups:
        try:
            dist = trajectory_distribution(params, problem)
        except ImproperDistributionError:
            return np.inf, np.full_like(w, np.nan)
        expected = dist.expected_statistics()
        nll += sum(float(np.sum(M * S)) for M, S in zip(mats, stats, strict=True))
        nll += count * dist.log_normalizer
        for g, S, E in zip(grads, stats, expected, strict=True):
            g += S - count * E
    grad = vector_gradient(w, tuple(g / total for g in grads), n, structure, scales)
    return nll / total + 0.5 * l2 * float(w @ w), grad + l2 * w


def waypoint_lqr_objective(
    weights: Any,
    demos: Sequence[WaypointDemonstration],
    *,
    structure: str = "full",
    scales: tuple | None = None,
    l2: float = 0.0,
) -> tuple[float, np.ndarray]:
    """Mean NLL of ``demos`` (+ ``0.5 l2 |w|^2``) and its gradient at the parameter vector ``weights``.

    ``inf`` (gradient NaN) where the distribution is improper.
    """
    demos = _demos(demos, "waypoint_lqr_objective")
    n = demos[0].problem.n_joints
    w = np.asarray(weights, dtype=np.float64)
    return _objective(w, _groups(demos), n, structure, scales, float(l2))


def _split_units(flat: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """The three units from their flattened concatenation (vectors or square matrices)."""
    sizes = (4 * n + 1, 3 * n, 3 * n)
    if flat.size == sum(sizes):
        cuts = np.cumsum(sizes)[:-1]
        return tuple(np.split(flat, cuts))
    out, i = [], 0
    for s in sizes:
        out.append(flat[i : i + s * s].reshape(s, s))
        i += s * s
    return tuple(out)


def _projected(grad: np.ndarray, w: np.ndarray, bounds: list) -> np.ndarray:
    """The gradient with the entries held at a bound, or pushing out through one, zeroed."""
    g = grad.copy()
    for i, (lo, hi) in enumerate(bounds):
        if lo is not None and hi is not None and lo == hi:
            g[i] = 0.0
        elif hi is not None and w[i] >= hi and g[i] < 0:
            g[i] = 0.0
        elif lo is not None and w[i] <= lo and g[i] > 0:
            g[i] = 0.0
    return g


def moment_residual(params: WaypointLQRParams, demos: Sequence[WaypointDemonstration]) -> float:
    """Expectation matching at ``params``: the largest entry of
    ``|mean_i S_i - mean_i E[S | problem_i]|`` over the three statistics, entry ``(j, k)`` divided
    by ``sqrt(mean_i S_i[j, j] mean_i S_i[k, k])`` (a relative residual; entries the
    demonstrations never vary excluded).

    Zero (to rounding) exactly at an unregularised optimum with no bound active: the gradient of
    the mean NLL in the matrices is that difference (the paper's expectation matching).
    """
    demos = _demos(demos, "moment_residual")
    groups = _groups(demos)
    total = sum(c for _, c, _ in groups)
    emp = [np.zeros_like(m) for m in (params.theta, params.theta_w, params.theta_f)]
    mod = [np.zeros_like(m) for m in emp]
    for problem, count, stats in groups:
        expected = trajectory_distribution(params, problem).expected_statistics()
        for e, m, S, E in zip(emp, mod, stats, expected, strict=True):
            e += S / total
            m += count * E / total
    worst = 0.0
    for (second, floor), e, m in zip(_second_moments(demos), emp, mod, strict=True):
        keep = np.diag(second) > floor
        sd = np.sqrt(np.abs(np.diag(e)))
        unit = np.outer(sd, sd)[np.ix_(keep, keep)]
        worst = max(worst, float(np.max(np.abs(e - m)[np.ix_(keep, keep)] / unit, initial=0.0)))
    return worst


class WaypointLQR(Estimator):
    """Waypoint-based MaxEnt inverse LQR (paper 001): a Gaussian trajectory model around a path.

    Parameters
    ----------
    structure : {"full", "diagonal"}, default "full"
        ``"full"``: every matrix ``L L^T`` (log-Cholesky, ``(4n+1)(4n+2)/2 + 3n(3n+1)`` weights;
        941 for 7 joints). ``"diagonal"``: diagonal matrices (``10 n + 1`` weights).
    units : {"whiten", "diagonal"}, default "whiten"
        The units of the weights (``structure="full"`` only; ``"diagonal"`` structures always use
        diagonal units). ``"whiten"``: ``M = U^T L L^T U`` with ``U^T U = Sigma^-1 / (2 b)``
        (:func:`whitening_units`): the demonstrations' statistics have unit second moments and
        the problem is well conditioned. ``"diagonal"``: ``M = diag(c) L L^T diag(c)``
        (:func:`demonstration_scales`), the earlier form, which leaves the near-collinearity of
        ``a_t = phi_{t+1}`` and ``phi_t`` to the optimiser (it does not converge in 200 iterations
        on 7-joint arm data).
    l2 : float, default 1.0
        Strength of ``0.5 l2 |weights|^2``, a pull towards the moment-matched cost
        (``weights_ = 0``). The default was chosen by held-out log-likelihood of arm
        demonstrations (docs/lqr.md, "Learning").
    log_bound : float, default 5.0
        Bound on the log-diagonal weights. Entries that the demonstrations never vary
        (:func:`never_varying`) are held at ``+log_bound``, their constrained optimum.
    init : None or array of shape (n_parameters,), default None
        Starting weights (default zeros: the moment-matched diagonal cost).
    max_iter : int, default 500
    tol : float, default 1e-10
        Relative tolerance of L-BFGS on the loss (and its absolute tolerance on the largest
        projected-gradient entry).
    progress : bool, default True

    Attributes
    ----------
    weights_ : array, shape (n_parameters,)
        The fitted parameter vector (:mod:`hioc.lqr.parameterization`).
    params_ : WaypointLQRParams
        The fitted ``theta``, ``theta_w``, ``theta_f``.
    scales_ : array
        The units, flattened and concatenated: three vectors of sizes 4n+1, 3n, 3n (diagonal
        units) or three square matrices of those sizes (whitening units).
    grad_norm_ : float
        Norm of the objective's projected gradient at the fitted weights (entries held at or
        pushing against a bound excluded): the convergence evidence.
    moment_residual_ : float
        Expectation-matching residual at the fit (:func:`moment_residual`): the largest
        ``|mean_i S_i - mean_i E[S | problem_i]|`` relative to the demonstrations' statistics
        (unitless; 0 at an unregularised interior optimum, > 0 where the L2 term holds back).
    n_joints_ : int
    loss_, history_, n_iter_, converged_, n_features_in_
        As for every hioc estimator.
    """

    _kind = "hioc.WaypointLQR"
    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {
        "structure": [Options(*STRUCTURES)],
        "units": [Options("whiten", "diagonal")],
        "l2": [Interval(float, 0.0, None, closed="left")],
        "log_bound": [Interval(float, 0.0, None)],
        "init": [None, "array-like"],
        "max_iter": [Interval(int, 1, None, closed="left")],
        "tol": [Interval(float, 0.0, None)],
        "progress": [InstanceOf(bool)],
    }

    def __init__(
        self,
        *,
        structure: str = "full",
        units: str = "whiten",
        l2: float = 1.0,
        log_bound: float = 5.0,
        init: Any = None,
        max_iter: int = 500,
        tol: float = 1e-10,
        progress: bool = True,
    ) -> None:
        self.structure = structure
        self.units = units
        self.l2 = l2
        self.log_bound = log_bound
        self.init = init
        self.max_iter = max_iter
        self.tol = tol
        self.progress = progress

    def fit(
        self, demos: Sequence[WaypointDemonstration], *, callback: EstimatorCallback | None = None
    ) -> WaypointLQR:
        """Fit the cost matrices to demonstrated trajectories (each under its own problem).

        ``callback(model, record)`` is called with every history record; returning True stops.
        """
        self._validate_params()
        demos = _demos(demos, type(self).__name__)
        n = demos[0].problem.n_joints
        size = n_parameters(n, self.structure)
        w0 = np.zeros(size) if self.init is None else np.asarray(self.init, dtype=np.float64)
        if w0.shape != (size,) or not np.all(np.isfinite(w0)):
            raise InvalidParameterError(
                f"The 'init' parameter of WaypointLQR must be a finite array of shape ({size},) "
                f"for {n} joints and structure {self.structure!r}. Got shape {w0.shape} instead."
            )
        whiten = self.structure == "full" and self.units == "whiten"
        scales = whitening_units(demos) if whiten else demonstration_scales(demos)
        groups = _groups(demos)
        mask = log_diagonal_mask(n, self.structure)
        b = float(self.log_bound)
        held = never_varying(demos, self.structure)
        bounds = [
            (b, b) if h else ((-b, b) if m else (None, None))
            for m, h in zip(mask, held, strict=True)
        ]
        w0 = np.where(mask, np.clip(w0, -b, b), w0)
        w0 = np.where(held, b, w0)
        structure, l2 = self.structure, float(self.l2)
        self.n_joints_ = n
        self.scales_ = np.concatenate([np.ravel(c) for c in scales])

        def fun(w: np.ndarray) -> tuple[float, np.ndarray]:
            return _objective(w, groups, n, structure, scales, l2)

        res = lbfgs(
            fun, w0, bounds=bounds, max_iter=self.max_iter, tol=self.tol,
            progress=self.progress, desc="WaypointLQR (L-BFGS)",
            callback=self._optimizer_callback(callback, "fit"),
        )  # fmt: skip
        self._finish_fit({"fit": res}, final=res)
        self.params_ = self._params(self.weights_)
        _, grad = fun(self.weights_)
        self.grad_norm_ = float(np.linalg.norm(_projected(grad, self.weights_, bounds)))
        self.moment_residual_ = moment_residual(self.params_, demos)
        return self

    # ------------------------------------------------------------------------------- the model
    def _scales(self) -> tuple[np.ndarray, ...]:
        return _split_units(self.scales_, self.n_joints_)

    def _params(self, w: np.ndarray) -> WaypointLQRParams:
        return matrices_from_vector(w, self.n_joints_, self.structure, self._scales())

    def _set_iterate(self, w: np.ndarray, stage: str) -> None:
        self.weights_ = w
        self.params_ = self._params(w)

    def _fitted_params(self) -> WaypointLQRParams:
        self._check_fitted()
        return self.params_

    def distribution(self, problem: WaypointProblem) -> TrajectoryGaussian:
        """The fitted trajectory distribution of ``problem`` (mean, covariances, samples)."""
        params = self._fitted_params()
        return trajectory_distribution(params, problem)

    def sample(self, problem: WaypointProblem, m: int, rng: np.random.Generator) -> np.ndarray:
        """``m`` trajectories (m, T+1, n) of ``problem`` under the fitted cost."""
        return self.distribution(problem).sample(m, rng)

    def log_likelihood(self, demos: Sequence[WaypointDemonstration]) -> np.ndarray:
        """Log-density of every demonstrated trajectory under its problem, shape (n,)."""
        params = self._fitted_params()
        demos = _demos(demos, "log_likelihood")
        if demos[0].problem.n_joints != self.n_joints_:
            raise InvalidDemonstrationError(
                f"this WaypointLQR was fitted on {self.n_joints_} joints; the demonstrations have "
                f"{demos[0].problem.n_joints}."
            )
        cache: dict[int, TrajectoryGaussian] = {}
        out = np.empty(len(demos))
        for i, d in enumerate(demos):
            dist = cache.get(id(d.problem))
            if dist is None:
                dist = cache[id(d.problem)] = trajectory_distribution(params, d.problem)
            out[i] = dist.log_prob(d.trajectory)
        return out

    # ----------------------------------------------------------------------------- persistence
    def _get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        extra = {"n_joints": int(self.n_joints_)}
        for name in ("grad_norm_", "moment_residual_"):
            if hasattr(self, name):
                extra[name.rstrip("_")] = float(getattr(self, name))
        return {"scales": self.scales_}, extra

    @classmethod
    def _upgrade_params(cls, params: dict[str, Any], header: dict[str, Any]) -> dict[str, Any]:
        # Files written before ``units`` existed hold diagonal units.
        return {"units": "diagonal", **params}

    def _set_state(self, arrays: dict[str, np.ndarray], extra: dict[str, Any]) -> None:
        n = check_saved_value(extra, "n_joints", "int")
        if n < 1:
            raise ModelFileError(f"n_joints must be a positive int; got {n!r}.")
        scales = check_saved_array(arrays, "scales", ndim=1)
        sizes = (10 * n + 1, (4 * n + 1) ** 2 + 18 * n**2)
        if scales.shape[0] not in sizes or not np.all(np.isfinite(scales)):
            raise ModelFileError(
                f"'scales' must hold {sizes[0]} positive numbers (diagonal units) or {sizes[1]} "
                f"(whitening matrices) for {n} joints; got shape {scales.shape}."
            )
        if scales.shape[0] == sizes[0] and not np.all(scales > 0):
            raise ModelFileError("diagonal 'scales' must be positive.")
        if self.weights_.shape != (n_parameters(n, self.structure),):
            raise ModelFileError(
                f"'weights' has {self.weights_.size} entries; {n} joints with structure "
                f"{self.structure!r} need {n_parameters(n, self.structure)}."
            )
        self.n_joints_ = int(n)
        self.scales_ = scales
        self.params_ = self._params(self.weights_)
        for name in ("grad_norm", "moment_residual"):
            if isinstance(extra.get(name), float):
                setattr(self, name + "_", extra[name])
