"""The soft (MaxEnt) Riccati recursion of paper 001 and the Gaussian over trajectories it gives.

With deterministic dynamics ``s_{t+1} = A s_t + B a_t`` the paper's soft value function is exact
marginalisation of ``exp(-E)`` (:mod:`hioc.lqr.model` for ``E``). Every value is a homogeneous
quadratic form of the state, ``V_t(s) = s^T P_t s`` (the constant entry of ``s`` carries the linear
and constant terms), and one backward pass gives them all::

    P_T = D_G^T Theta_f D_G
    G_t = Theta + F^T P_{t+1} F,              F = [B, A]  (so s_{t+1} = F [a; s])
    Q_t(s, a) = [a; s]^T G_t [a; s]
    V_t(s) = softmin_a Q_t = -log int exp(-Q_t) da + [t in t_w] (s - s_w)^T Theta_w (s - s_w)
           = s^T (G_ss - G_sa G_aa^-1 G_as) s + 1/2 log det G_aa - n/2 log pi + waypoint term

The policy is ``pi_t(a | s) = exp(-(Q_t - softmin Q_t))``: Gaussian with mean ``K_t s``,
``K_t = -G_aa^-1 G_as``, and covariance ``(2 G_aa)^-1``; the partition function of the whole
trajectory distribution is ``log Z = -V_0(s_0)``. A forward pass then gives the exact mean and
covariance of every state, and the expectations the learning gradient needs.

Numerical form (stable for long horizons and near-singular Theta): ``G_aa`` is factored by
Cholesky, ``G_aa = L L^T``, once per step; the Schur complement is formed as
``G_ss - Y^T Y`` with ``Y = L^-1 G_as`` (symmetric positive semi-definite by construction, no
explicit inverse), every ``P_t`` and covariance is re-symmetrised, ``log det G_aa`` is
``2 sum log diag L``, and the noise factor ``L^-T / sqrt 2`` samples the policy. A step whose
``G_aa`` is not numerically positive definite raises :class:`ImproperDistributionError` (the
integral over the action diverges): keep ``Theta``'s action block positive definite.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hioc.errors import ImproperDistributionError, InvalidParameterError
from hioc.lqr import kernels
from hioc.lqr.model import WaypointLQRParams, WaypointProblem, demo_states

__all__ = [
    "ImproperDistributionError",
    "TrajectoryGaussian",
    "demo_statistics",
    "soft_riccati",
    "trajectory_cost",
    "trajectory_distribution",
]

_LOG_PI = float(np.log(np.pi))


def _check(params: WaypointLQRParams, problem: WaypointProblem) -> None:
    if not isinstance(params, WaypointLQRParams):
        raise InvalidParameterError(
            f"params must be a hioc.lqr.WaypointLQRParams; got {type(params).__name__}."
        )
    if not isinstance(problem, WaypointProblem):
        raise InvalidParameterError(
            f"problem must be a hioc.lqr.WaypointProblem; got {type(problem).__name__}."
        )
    if params.n_joints != problem.n_joints:
        raise InvalidParameterError(
            f"the parameters are for {params.n_joints} joints, the problem has "
            f"{problem.n_joints}; fit or build WaypointLQRParams for {problem.n_joints} joints."
        )


def _sparse(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(F)
    return rows.astype(np.int64), cols.astype(np.int64), np.ascontiguousarray(F[rows, cols])


def _dynamics_arrays(problem: WaypointProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nonzeros of ``F = [B, A]`` (cached on the problem)."""
    if "F" not in problem._cache:
        A, B = problem.dynamics()
        problem._cache["F"] = _sparse(np.hstack([B, A]))
    return problem._cache["F"]


def _centred(problem: WaypointProblem) -> WaypointProblem:
    """The same problem in goal-centred joint angles (``phi - goal``; cached on the problem)."""
    if "centred" not in problem._cache:
        g = problem.goal
        problem._cache["centred"] = WaypointProblem(
            problem.start - g, np.zeros_like(g), problem.waypoints - g, problem.times,
            problem.horizon, problem.dt,
        )  # fmt: skip
    return problem._cache["centred"]


def _shift(size: int, n: int, rows: int, goal: np.ndarray, sign: float) -> np.ndarray:
    """``I + sign [g; ..; g; 0..; 0] e_last^T`` of ``size``: adds ``sign * goal`` to the first
    ``rows`` blocks of ``n`` entries through the constant last entry."""
    T = np.eye(size)
    T[: rows * n, -1] = sign * np.tile(goal, rows)
    return T


def _backward(theta, theta_w, theta_f, problem):
    n, T = problem.n_joints, problem.horizon
    d = 3 * n + 1
    wp_index = np.full(T, -1, dtype=np.int64)
    wp_index[problem.times] = np.arange(problem.times.size)
    D_w, D_G = problem.deviations()
    if problem.times.size:
        wp_terms = D_w.transpose(0, 2, 1) @ theta_w @ D_w
    else:
        wp_terms = np.zeros((1, d, d))
    P_T = D_G.T @ theta_f @ D_G
    K, N, P, failed, pivot = kernels.backward(
        np.ascontiguousarray(theta), P_T, wp_index, wp_terms,
        *_dynamics_arrays(problem), n, 0.5 * n * _LOG_PI,
    )  # fmt: skip
    if failed >= 0:
        raise ImproperDistributionError(
            f"the trajectory distribution is improper: at step t={failed} the action block G_aa "
            f"of the soft Q-function is not positive definite (Cholesky pivot {pivot:.3g}). Make "
            "Theta's action block (theta[:n, :n]) positive definite, e.g. by adding a multiple of "
            "the identity."
        )
    if not np.all(np.isfinite(P[0])):
        raise ImproperDistributionError(
            "the soft Riccati pass overflowed (non-finite values): the cost matrices are too large "
            "for this horizon and time step; scale them down or use a larger dt."
        )
    return K, N, P


def _centred_pass(params: WaypointLQRParams, problem: WaypointProblem):
    """The backward pass in goal-centred coordinates: ``(centred problem, Tx, K', N, P')``.

    The model is the same; only the arithmetic moves. In absolute angles the final penalty
    ``(s_T - s_G)^T Theta_f (s_T - s_G)`` puts ``goal^T Theta_f goal`` into the constant entry of
    every value matrix, and a firm final penalty (the demonstrations end exactly at the goal, so
    the fit makes ``Theta_f``'s angle block large) then cancels to rounding noise in ``log Z``
    (1e-5 at ``Theta_f ~ 1e11``). Centred at the goal, ``s_G = 0`` and nothing cancels:
    ``x' = Tx x`` with ``x = [a; s]``, ``Theta' = Tx^-T Theta Tx^-1``; the dynamics and the
    deviation penalties are unchanged (differences of angles).
    """
    n = problem.n_joints
    centred = _centred(problem)
    Tx_inv = _shift(4 * n + 1, n, 2, problem.goal, 1.0)
    theta = Tx_inv.T @ params.theta @ Tx_inv
    theta = 0.5 * (theta + theta.T)
    K, N, P = _backward(theta, params.theta_w, params.theta_f, centred)
    return centred, Tx_inv, K, N, P


def soft_riccati(
    params: WaypointLQRParams, problem: WaypointProblem
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The backward pass: gains, noise factors and value matrices.

    Computed in goal-centred coordinates (see :func:`_centred_pass`) and returned in absolute ones.

    Returns
    -------
    K : array, shape (T, n, 3n+1)
        Policy mean gains, ``E[a_t | s_t] = K_t s_t``.
    N : array, shape (T, n, n)
        Noise factors (upper triangular), ``a_t = K_t s_t + N_t z``, ``z ~ N(0, I)``.
    P : array, shape (T+1, 3n+1, 3n+1)
        Value matrices, ``V_t(s) = s^T P_t s`` (``V_t`` includes the waypoint penalty at ``t``).

    Raises
    ------
    ImproperDistributionError
        Where ``G_aa`` of some step is not positive definite.
    """
    _check(params, problem)
    _, _, Kc, N, Pc = _centred_pass(params, problem)
    K, P = _absolute(problem, Kc, Pc)
    return K, N, P


def _absolute(problem: WaypointProblem, Kc: np.ndarray, Pc: np.ndarray):
    """Gains and value matrices back in absolute coordinates: ``s' = Ts s``,
    ``a = K' s' + goal`` so ``K = K' Ts + goal e^T``, and ``P = Ts^T P' Ts``."""
    n = problem.n_joints
    Ts = _shift(3 * n + 1, n, 1, problem.goal, -1.0)
    K = Kc @ Ts
    K[:, :, -1] += problem.goal
    P = Ts.T @ Pc @ Ts
    return K, 0.5 * (P + P.transpose(0, 2, 1))


@dataclass(frozen=True, eq=False)
class TrajectoryGaussian:
    """The Gaussian distribution over trajectories ``phi_0 .. phi_T`` of one problem.

    Attributes
    ----------
    problem : WaypointProblem
    params : WaypointLQRParams
    gains, noise, values : arrays
        ``K (T, n, d)``, ``N (T, n, n)``, ``P (T+1, d, d)`` of :func:`soft_riccati`.
    state_mean : array, shape (T+1, d)
        ``E[s_t]``.
    state_cov : array, shape (T+1, d, d)
        ``Cov[s_t]`` (zero at ``t = 0``).
    log_normalizer : float
        ``log Z = log int exp(-E) dphi_1..T = -V_0(s_0)``.
    """

    problem: WaypointProblem
    params: WaypointLQRParams
    gains: np.ndarray
    noise: np.ndarray
    values: np.ndarray
    state_mean: np.ndarray
    state_cov: np.ndarray
    log_normalizer: float
    _sum_x_moments: np.ndarray = field(repr=False)

    @property
    def mean(self) -> np.ndarray:
        """Mean joint angles, shape (T+1, n)."""
        return self.state_mean[:, : self.problem.n_joints]

    @property
    def marginal_cov(self) -> np.ndarray:
        """Covariance of the joint angles at every time, shape (T+1, n, n)."""
        n = self.problem.n_joints
        return self.state_cov[:, :n, :n]

    def closed_loop(self) -> np.ndarray:
        """``A + B K_t`` for every step, shape (T, d, d)."""
        A, B = self.problem.dynamics()
        return A[None] + np.einsum("ij,tjk->tik", B, self.gains)

    def joint_cov(self) -> np.ndarray:
        """Covariance of all joint angles ``phi_0 .. phi_T`` stacked, shape ((T+1) n, (T+1) n).

        ``Cov[s_u, s_t] = (A + B K_{u-1}) ... (A + B K_t) Cov[s_t]`` for ``u > t``; O(T^2 d^3).
        """
        n, T = self.problem.n_joints, self.problem.horizon
        M = self.closed_loop()
        out = np.zeros((T + 1, n, T + 1, n))
        for t in range(T + 1):
            c = self.state_cov[t]
            for u in range(t, T + 1):
                out[u, :, t, :] = c[:n, :n]
                out[t, :, u, :] = c[:n, :n].T
                if u < T:
                    c = M[u] @ c
        return out.reshape((T + 1) * n, (T + 1) * n)

    def sample(self, m: int, rng: np.random.Generator) -> np.ndarray:
        """``m`` trajectories drawn from the distribution, shape (m, T+1, n) (start included)."""
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise InvalidParameterError(f"m must be a positive int (number of samples); got {m!r}.")
        if not isinstance(rng, np.random.Generator):
            raise InvalidParameterError(
                f"rng must be a numpy.random.Generator; got {type(rng).__name__}. Use "
                "numpy.random.default_rng(seed)."
            )
        p = self.problem
        z = rng.standard_normal((p.horizon, p.n_joints, int(m)))
        out = kernels.sample_forward(
            self.gains, self.noise, p.initial_state(), *_dynamics_arrays(p), z
        )
        return np.ascontiguousarray(out.transpose(2, 0, 1))

    def log_prob(self, trajectory: Any) -> float | np.ndarray:
        """Log-density ``-E(traj) - log Z`` of a trajectory (T+1, n) or a batch (m, T+1, n).

        A density over ``phi_1 .. phi_T`` in ``R^{T n}``; ``trajectory[..., 0, :]`` must be the start.
        """
        traj = np.asarray(trajectory, dtype=np.float64)
        shape = (self.problem.horizon + 1, self.problem.n_joints)
        if traj.shape[-2:] != shape or traj.ndim not in (2, 3):
            raise InvalidParameterError(
                f"trajectory must have shape {shape} or (m, *{shape}); got {traj.shape}."
            )
        if not np.allclose(traj[..., 0, :], self.problem.start, rtol=0.0, atol=1e-9):
            raise InvalidParameterError(
                "trajectory[0] must be the problem's start: the distribution is conditioned on it."
            )
        batch = traj.reshape(-1, *shape)
        costs = np.array([trajectory_cost(self.params, self.problem, x) for x in batch])
        out = -costs - self.log_normalizer
        return float(out[0]) if traj.ndim == 2 else out

    def expected_statistics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Model expectations of the sufficient statistics of :func:`demo_statistics`.

        ``E[sum_t x_t x_t^T]`` (x = [a; s], t < T), ``E[sum_k dev_k dev_k^T]`` over the waypoints
        and ``E[dev_T dev_T^T]`` at the goal; the gradient of ``log Z`` with respect to
        ``theta, theta_w, theta_f`` is minus these.
        """
        p = self.problem
        T = p.horizon
        e_theta = self._sum_x_moments
        D_w, D_G = p.deviations()
        # E[dev dev^T] = D Cov D^T + E[dev] E[dev]^T: the mean deviation is formed first, so a
        # state close to its target does not cancel two large second moments.
        dev = np.einsum("kij,kj->ki", D_w, self.state_mean[p.times])
        e_w = (D_w @ self.state_cov[p.times] @ D_w.transpose(0, 2, 1)).sum(axis=0) + dev.T @ dev
        dev_f = D_G @ self.state_mean[T]
        e_f = D_G @ self.state_cov[T] @ D_G.T + np.outer(dev_f, dev_f)
        return 0.5 * (e_theta + e_theta.T), 0.5 * (e_w + e_w.T), 0.5 * (e_f + e_f.T)


def trajectory_distribution(
    params: WaypointLQRParams, problem: WaypointProblem
) -> TrajectoryGaussian:
    """The Gaussian over trajectories of ``problem`` under the cost ``params`` (paper 001).

    One backward soft Riccati pass (:func:`soft_riccati`) and one forward pass of the moments::

        E[s_{t+1}] = M_t E[s_t],  Cov[s_{t+1}] = M_t Cov[s_t] M_t^T + B N_t N_t^T B^T,
        M_t = A + B K_t

    Raises
    ------
    ImproperDistributionError
        Where ``exp(-cost)`` is not integrable (an action block not positive definite).
    """
    _check(params, problem)
    centred, Tx_inv, Kc, N, Pc = _centred_pass(params, problem)
    s0 = centred.initial_state()
    mean, cov, ex = kernels.forward_moments(Kc, N, s0, *_dynamics_arrays(centred))
    log_z = -float(s0 @ Pc[0] @ s0)
    mean[:, : problem.n_joints] += problem.goal
    ex = Tx_inv @ ex @ Tx_inv.T
    K, P = _absolute(problem, Kc, Pc)
    return TrajectoryGaussian(problem, params, K, N, P, mean, cov, log_z, 0.5 * (ex + ex.T))


def demo_statistics(
    problem: WaypointProblem, trajectory: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sufficient statistics of a trajectory: the cost is linear in the parameters,
    ``E = <theta, S_theta> + <theta_w, S_w> + <theta_f, S_f>``.

    Returns
    -------
    S_theta : array (4n+1, 4n+1)
        ``sum_{t<T} x_t x_t^T``, ``x_t = [a_t; s_t] = [phi_{t+1}; s_t]``.
    S_w : array (3n, 3n)
        ``sum_k (s_{t_k} - s_{w_k})(s_{t_k} - s_{w_k})^T`` over the first 3n state entries.
    S_f : array (3n, 3n)
        ``(s_T - s_G)(s_T - s_G)^T``.
    """
    S = demo_states(problem, trajectory)
    n = problem.n_joints
    X = np.hstack([S[1:, :n], S[:-1]])
    dev_w = np.array(
        [problem.deviation(w) @ S[t] for t, w in zip(problem.times, problem.waypoints, strict=True)]
    ).reshape(-1, 3 * n)
    dev_f = problem.deviation(problem.goal) @ S[-1]
    return X.T @ X, dev_w.T @ dev_w, np.outer(dev_f, dev_f)


def trajectory_cost(params: WaypointLQRParams, problem: WaypointProblem, trajectory: Any) -> float:
    """The total cost ``E`` (state-action, waypoint and final terms) of one trajectory (T+1, n)."""
    _check(params, problem)
    s_theta, s_w, s_f = demo_statistics(problem, trajectory)
    return float(
        np.sum(params.theta * s_theta) + np.sum(params.theta_w * s_w) + np.sum(params.theta_f * s_f)
    )
