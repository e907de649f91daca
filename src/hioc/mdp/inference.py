"""Maximum causal entropy inference on tabular MDPs (Ziebart 2010, ch. 6 and 9).

The soft Bellman backup over expectations (Ziebart's thesis, Eqs. 9.1-9.3)::

    Q_t(s, a) = r(s, a) + gamma * sum_s' P(s' | s, a) V_{t+1}(s')
    V_t(s)    = log sum_a exp Q_t(s, a)              (V = 0 in terminal states, V_H = 0)
    pi_t(a|s) = exp(Q_t(s, a) - V_t(s))

with a finite horizon H (time-varying V, Q, pi; ``V`` has H + 1 rows, the last one zero) or an infinite
horizon (stationary; a gamma-contraction for gamma < 1, and for gamma = 1 finite only while the soft
policy reaches a terminal state: the sweeps detect divergence and raise). Rewards, not costs: a larger
reward makes an action more likely. Occupancies are the forward pass under ``pi``.

The gradient of the causal log-likelihood ``sum_t log pi_t(a_t | s_t)`` of demonstrations with
respect to every ``r(s, a)`` is exact (not the expected-feature-matching surrogate): it is the
demonstrated state-action counts minus the flow of one forward pass that starts from the demonstrated
states and, at every step, removes the successor distribution of the demonstrated action (the
derivative of ``gamma E[V_{t+1}]`` inside ``Q_t``). Its expectation over the dynamics is the familiar
"demonstrated minus expected counts" of imitation's MCE IRL.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hioc.errors import (
    ConvergenceError,
    DivergenceError,
    InvalidDemonstrationError,
    InvalidMDPError,
)
from hioc.mdp import kernels as K
from hioc.mdp.record import TabularMDP
from hioc.mdp.trajectory import MDPTrajectory

__all__ = [
    "Occupancy",
    "SoftValues",
    "check_reward",
    "mce_gradient",
    "mce_log_likelihood",
    "mce_occupancy",
    "mce_values",
]


def check_reward(mdp: TabularMDP, reward: Any) -> np.ndarray:
    """Validate a reward of shape (S,) (per state) or (S, A); return it flat, (S * A,) float64.

    Raises :class:`hioc.InvalidMDPError` naming the state (and action) of a non-finite entry.
    """
    S, A = mdp.n_states, mdp.n_actions
    r = np.asarray(reward, dtype=np.float64)
    if r.shape == (S,):
        bad = np.flatnonzero(~np.isfinite(r))
        if bad.size:
            raise InvalidMDPError(
                f"reward of state {int(bad[0])} is {float(r[bad[0]])!r}; rewards must be finite."
            )
        return np.repeat(r, A)
    if r.shape != (S, A):
        raise InvalidMDPError(
            f"reward must have shape (n_states,) = ({S},) or (n_states, n_actions) = ({S}, {A}); "
            f"got {r.shape}."
        )
    bad = np.argwhere(~np.isfinite(r) & mdp.available)
    if bad.size:
        s, a = (int(v) for v in bad[0])
        raise InvalidMDPError(
            f"reward of state {s}, action {a} is {float(r[s, a])!r}; rewards must be finite."
        )
    return np.where(mdp.available, r, 0.0).ravel()


@dataclass(frozen=True, eq=False)
class SoftValues:
    """Soft values of a reward (finite horizon: ``values`` (H + 1, S); infinite: (S,)).

    ``q(t)`` and ``policy(t)`` give one step's Q (S, A) and pi (S, A); ``Q`` and ``pi`` give every
    step at once, (H, S, A) (or (S, A) for the infinite horizon), which is H times larger than
    ``values``. Unavailable actions and terminal states have Q = -inf and pi = 0.
    ``log_policy`` (H, S*A) holds ``log pi_t`` when the backward pass kept it (finite horizon,
    ``store_policy``), so that forward passes need not recompute Q.
    """

    mdp: TabularMDP
    reward: np.ndarray
    values: np.ndarray
    sweeps: int
    error_bound: float
    log_policy: np.ndarray | None = None

    @property
    def finite(self) -> bool:
        return self.values.ndim == 2

    def _next(self, t: int) -> np.ndarray:
        if not self.finite:
            return self.values
        H = self.values.shape[0] - 1
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or not 0 <= t < H:
            raise InvalidMDPError(f"time step t must be an int in 0..{H - 1}; got {t!r}.")
        return self.values[t + 1]

    def q(self, t: int = 0) -> np.ndarray:
        """Q_t(s, a), shape (S, A)."""
        m = self.mdp
        out = np.empty(m.n_states * m.n_actions)
        K.q_values.pick(m.n_transitions)(
            m.indptr, m.next_states, m.probs, self.reward, m.terminal, m.discount, m.n_actions,
            self._next(t), out,
        )  # fmt: skip
        return out.reshape(m.n_states, m.n_actions)

    def policy(self, t: int = 0) -> np.ndarray:
        """pi_t(a | s) = exp(Q_t - V_t), shape (S, A); rows of terminal states are zero."""
        if self.log_policy is not None:
            self._next(t)  # checks t
            return np.exp(self.log_policy[t]).reshape(self.mdp.n_states, self.mdp.n_actions)
        v = self.values[t] if self.finite else self.values
        with np.errstate(invalid="ignore"):
            return np.exp(self.q(t) - v[:, None])

    @property
    def Q(self) -> np.ndarray:
        if not self.finite:
            return self.q()
        return np.stack([self.q(t) for t in range(self.values.shape[0] - 1)])

    @property
    def pi(self) -> np.ndarray:
        if not self.finite:
            return self.policy()
        return np.stack([self.policy(t) for t in range(self.values.shape[0] - 1)])


def mce_values(
    mdp: TabularMDP,
    reward: Any,
    *,
    tol: float = 1e-10,
    max_sweeps: int = 100_000,
    init: SoftValues | np.ndarray | None = None,
    parallel: bool | str = True,
    store_policy: bool | None = None,
) -> SoftValues:
    """Maximum causal entropy soft values for ``reward`` (S,) or (S, A).

    Finite horizon (``mdp.horizon = H``): one backward pass of H steps, exact. Infinite horizon:
    Jacobi sweeps from ``init`` (previous values, a warm start) or zero until the error bound is
    below ``tol``: ``gamma / (1 - gamma)`` times the last change for gamma < 1, the observed
    contraction rate for gamma = 1.

    ``store_policy`` (finite horizon) keeps ``log pi_t`` (H, S*A) for the forward passes (saves one
    sparse pass each); None keeps it when it takes at most ``STORE_POLICY_BYTES``.

    ``parallel``: True runs the threaded kernels where they pay (large problem, idle cores), False
    the serial ones, "always" the threaded ones.

    Raises
    ------
    DivergenceError
        gamma = 1 and the soft values grow without bound (the soft policy can loop forever without
        reaching a terminal state and the rewards along the loops are too large).
    ConvergenceError
        The tolerance was not reached in ``max_sweeps`` sweeps.
    """
    r = check_reward(mdp, reward)
    S, gamma = mdp.n_states, mdp.discount
    backup = _Backup(mdp, r, parallel)
    if mdp.horizon is not None:
        H = mdp.horizon
        V = np.zeros((H + 1, S))
        if store_policy is None:
            store_policy = H * r.size * 8 <= STORE_POLICY_BYTES
        L = np.empty((H, r.size)) if store_policy else None
        for t in range(H - 1, -1, -1):
            backup(V[t + 1], V[t], None if L is None else L[t])
        return SoftValues(mdp, r, V, H, 0.0, L)
    v = np.zeros(S)
    if init is not None:
        v0 = init.values if isinstance(init, SoftValues) else np.asarray(init, dtype=np.float64)
        if v0.shape == (S,) and np.all(np.isfinite(v0)):
            v = v0.copy()
    w = np.empty(S)
    deltas: list[float] = []
    for k in range(1, max_sweeps + 1):
        backup(v, w)
        with np.errstate(invalid="ignore"):
            delta = float(np.max(np.abs(w - v)))
        v, w = w, v
        deltas.append(delta)
        if not np.isfinite(delta):
            _diverged(k, deltas)
        rate = gamma if gamma < 1.0 else _rate(deltas, 10)
        if delta == 0.0 or (rate < 1.0 and delta * rate / (1.0 - rate) <= tol):
            return SoftValues(mdp, r, v, k, delta * rate / (1.0 - rate) if delta else 0.0)
        if gamma == 1.0 and k >= 30:
            rate10 = _rate(deltas, 10)
            if (
                rate10 >= 1.0
                or np.log(tol * (1 - rate10) / delta) / np.log(rate10) > max_sweeps - k
            ):
                _diverged(k, deltas)
    raise ConvergenceError(
        f"soft values did not reach tol={tol:g} in {max_sweeps} sweeps (last change "
        f"{deltas[-1]:.3g}, discount {gamma}); raise max_sweeps or tol, or use a finite horizon."
    )


STORE_POLICY_BYTES = 1 << 30
"""Finite-horizon soft values keep ``log pi`` (H * S * A floats) when it fits in this many bytes."""


class _Backup:
    """One soft Bellman backup ``out = softmax_a (r + gamma P v_next)``: the gather and the maxima in
    a compiled kernel, the exp and log in numpy's vectorised loops."""

    def __init__(self, mdp: TabularMDP, r: np.ndarray, parallel: bool | str) -> None:
        S, A = mdp.n_states, mdp.n_actions
        self.kernel = K.q_max.pick(mdp.n_transitions, parallel)
        self.finish = K.soft_finish.pick(mdp.n_transitions, parallel)
        self.args = (mdp.indptr, mdp.next_states, mdp.probs, r, mdp.terminal, mdp.discount, A)
        self.q = np.empty(S * A)
        self.m = np.empty(S)
        self.terminal, self.A = mdp.terminal, A

    def __call__(
        self, v_next: np.ndarray, out: np.ndarray, log_pi: np.ndarray | None = None
    ) -> None:
        """``out = V`` from ``v_next``; with ``log_pi`` (S*A,) also ``Q - V`` into it."""
        self.kernel(*self.args, v_next, self.q, self.m)
        if log_pi is None:
            np.exp(self.q, out=self.q)
            self.finish(self.q, self.m, self.terminal, self.A, out)
            return
        np.exp(self.q, out=log_pi)
        self.finish(log_pi, self.m, self.terminal, self.A, out)
        # log pi = (Q - m) - (V - m); terminal states take no action
        shift = np.where(self.terminal, np.inf, out - self.m)
        np.subtract(self.q.reshape(-1, self.A), shift[:, None], out=log_pi.reshape(-1, self.A))


def _rate(deltas: list[float], window: int) -> float:
    if len(deltas) <= window or deltas[-1 - window] <= 0:
        return 1.0
    return (deltas[-1] / deltas[-1 - window]) ** (1.0 / window)


def _diverged(sweep: int, deltas: list[float]) -> None:
    raise DivergenceError(
        f"the maximum causal entropy soft values diverge: after {sweep} undiscounted sweeps they "
        f"still change by {deltas[-1]:.3g} per sweep without contracting, so the soft policy keeps "
        "collecting reward on paths that never reach a terminal state. Lower the rewards, pass "
        "discount < 1, or set a finite horizon."
    )


@dataclass(frozen=True, eq=False)
class Occupancy:
    """Expected visits under the MCE policy.

    ``state`` (S,): expected (discounted) number of visits of each state, including the arrival in
    a terminal state and, for a finite horizon, the state at time H; ``state_action`` (S, A): expected
    (discounted) number of times each action is taken; ``by_time`` (H + 1, S): the undiscounted
    distribution of ``s_t`` (mass that has ended in a terminal state removed), finite horizon only
    and only when asked for.
    """

    state: np.ndarray
    state_action: np.ndarray
    by_time: np.ndarray | None


def _forward_finite(mdp, values, s_ptr, s_idx, s_w, sa_ptr, sa_idx, sa_w, decay, store, parallel):
    """Time-varying forward pass under ``pi_t = exp(Q_t - V_t)`` with injected masses.

    ``d_t`` starts at zero; at each step ``t`` the state masses ``s_w[s_ptr[t]:s_ptr[t+1]]`` are added
    at ``s_idx``, the flow ``x_t = d_t * pi_t`` is added to ``counts`` (S*A,), the masses ``sa_w`` are
    removed from it at ``sa_idx`` (``sa_ptr`` by time) and ``d_{t+1} = decay * P^T (x_t - m_t)``.
    Returns ``(D, counts)``: ``D[t] = d_t`` (H + 1, S) with ``store``, else ``D[0] = d_H``.
    """
    S, A = mdp.n_states, mdp.n_actions
    tptr, tsa, tprob = mdp.transposed()
    V = values.values
    H = V.shape[0] - 1
    nnz = mdp.n_transitions
    logits, push = K.flow_logits.pick(nnz, parallel), K.flow_push.pick(nnz, parallel)
    args = (mdp.indptr, mdp.next_states, mdp.probs, values.reward, mdp.terminal, mdp.discount, A)
    D = np.zeros((H + 1 if store else 1, S))
    counts = np.zeros(S * A)
    pi, y = np.empty(S * A), np.empty(S * A)
    d, d_next = np.zeros(S), np.empty(S)
    for t in range(H + 1):
        lo, hi = s_ptr[t], s_ptr[t + 1]
        if hi > lo:
            np.add.at(d, s_idx[lo:hi], s_w[lo:hi])
        if store:
            D[t] = d
        if t == H:
            break
        if values.log_policy is None:
            logits(*args, V[t], V[t + 1], d, pi)
            np.exp(pi, out=pi)
        else:
            np.exp(values.log_policy[t], out=pi)
        lo, hi = sa_ptr[t], sa_ptr[t + 1]
        push(tptr, tsa, tprob, A, pi, d, counts, y, sa_idx[lo:hi], sa_w[lo:hi], decay, d_next)
        d, d_next = d_next, d
    if not store:
        D[0] = d
    return D, counts


def _flow_stationary(mdp, values, mu, m_sa, tol, max_sweeps, parallel):
    """Solve ``d = mu + gamma P^T (d pi - m)`` by Jacobi sweeps; returns ``d pi`` (S*A,) and d."""
    S, A, gamma = mdp.n_states, mdp.n_actions, mdp.discount
    tptr, tsa, tprob = mdp.transposed()
    pi = np.nan_to_num(values.policy().ravel(), nan=0.0)
    sweep = K.flow_sweep.pick(mdp.n_transitions, parallel)
    d, w = mu.copy(), np.empty(S)
    y, change = np.empty(S * A), np.empty(S)
    scale = max(1.0, float(np.abs(mu).sum()))
    deltas: list[float] = []
    for k in range(1, max_sweeps + 1):
        delta = float(sweep(tptr, tsa, tprob, pi, A, mu, m_sa, gamma, d, w, y, change))
        d, w = w, d
        deltas.append(delta)
        rate = gamma if gamma < 1.0 else _rate(deltas, 10)
        if delta == 0.0 or (rate < 1.0 and delta * rate / (1.0 - rate) <= tol * scale):
            return d[:, None] * pi.reshape(S, A), d
        if not np.isfinite(delta) or (gamma == 1.0 and k >= 30 and _rate(deltas, 10) >= 1.0):
            raise DivergenceError(
                f"the expected visits diverge: after {k} sweeps the forward pass still changes by "
                f"{delta:.3g}; the soft policy does not reach a terminal state. Use discount < 1 or "
                "a finite horizon."
            )
    raise ConvergenceError(
        f"the forward pass did not reach tol={tol:g} in {max_sweeps} sweeps (last change "
        f"{deltas[-1]:.3g}); raise max_sweeps."
    )


def _as_values(mdp: TabularMDP, values: Any) -> SoftValues:
    if isinstance(values, SoftValues):
        if values.mdp is not mdp and (
            values.mdp.n_states != mdp.n_states or values.mdp.horizon != mdp.horizon
        ):
            raise InvalidMDPError("values were computed for another MDP; recompute them.")
        return values
    return mce_values(mdp, values)


def mce_occupancy(
    mdp: TabularMDP,
    values: SoftValues | Any,
    *,
    by_time: bool = False,
    tol: float = 1e-12,
    max_sweeps: int = 1_000_000,
    parallel: bool | str = True,
) -> Occupancy:
    """State and state-action occupancies of the MCE policy from ``mdp.initial``.

    ``values`` is a :class:`SoftValues` (or a reward, then solved first). The cumulative measures are
    discounted by ``mdp.discount`` (``sum_t gamma^t``), as imitation's ``Dcum``. Finite horizon:
    ``by_time=True`` also returns the (H + 1, S) distributions. Infinite horizon: Jacobi sweeps to
    ``tol`` (relative to the total mass).
    """
    values = _as_values(mdp, values)
    S, A = mdp.n_states, mdp.n_actions
    p0 = mdp.initial
    nz = np.flatnonzero(p0)
    if mdp.horizon is None:
        sa, d = _flow_stationary(mdp, values, p0, np.zeros(S * A), tol, max_sweeps, parallel)
        return Occupancy(d, sa, None)
    H = mdp.horizon
    s_ptr = np.zeros(H + 2, np.int64)
    s_ptr[1:] = nz.size
    empty_i, empty_f = np.zeros(0, np.int64), np.zeros(0)
    sa_ptr = np.zeros(H + 1, np.int64)
    gamma = mdp.discount
    # Discounted totals come from the stored per-time distributions when asked, else from a pass
    # whose propagation decays by gamma (the same sums, one array less).
    D, counts = _forward_finite(mdp, values, s_ptr, nz.astype(np.int64), p0[nz], sa_ptr, empty_i,
                                empty_f, 1.0 if by_time else gamma, by_time, parallel)  # fmt: skip
    if by_time:
        weights = gamma ** np.arange(H + 1)
        state = weights @ D
        sa_counts = _discounted_counts(mdp, values, D, weights) if gamma != 1.0 else counts
        return Occupancy(state, sa_counts.reshape(S, A), D)
    # state occupancy = sum_t gamma^t d_t: the action flow summed per state (non-terminal states,
    # t < H), the final d_H, and the mass in terminal states (it takes no action): its start and
    # its discounted arrivals gamma * P^T (action flow).
    term = mdp.terminal
    state = counts.reshape(S, A).sum(axis=1) + np.where(term, 0.0, D[0])
    if term.any():
        state = state + np.where(term, p0, 0.0) + _terminal_arrivals(mdp, counts, gamma)
    return Occupancy(state, counts.reshape(S, A), None)


def _discounted_counts(mdp, values, D, weights):
    S = mdp.n_states
    out = np.zeros(S * mdp.n_actions)
    for t in range(D.shape[0] - 1):
        out += weights[t] * (D[t][:, None] * values.policy(t)).ravel()
    return out


def _terminal_arrivals(mdp, counts, gamma):
    """Discounted mass entering terminal states: gamma * P^T (action flow), on terminal states only."""
    tptr, tsa, tprob = mdp.transposed()
    into = np.zeros(mdp.n_states)
    for s in np.flatnonzero(mdp.terminal):
        lo, hi = tptr[s], tptr[s + 1]
        into[s] = gamma * np.dot(tprob[lo:hi], counts[tsa[lo:hi]])
    return into


# ----------------------------------------------------------------------------- demonstrations
def _steps(mdp: TabularMDP, demos: Sequence[MDPTrajectory]):
    if isinstance(demos, MDPTrajectory):
        demos = [demos]
    if len(demos) == 0:
        raise InvalidDemonstrationError("no demonstrations given; pass at least one MDPTrajectory.")
    for i, d in enumerate(demos):
        if not isinstance(d, MDPTrajectory):
            raise InvalidDemonstrationError(
                f"demonstration {i} is a {type(d).__name__}, not a hioc.mdp.MDPTrajectory."
            )
        if d.mdp is not mdp:
            raise InvalidDemonstrationError(
                f"demonstration {i} belongs to another TabularMDP; build it on this one."
            )
    lengths = np.array([d.n_steps for d in demos])
    times = np.concatenate([np.arange(n) for n in lengths])
    states = np.concatenate([d.states[: d.n_steps] for d in demos])
    sa = np.concatenate([d.state_actions() for d in demos])
    owner = np.repeat(np.arange(len(demos)), lengths)
    return times, states, sa, owner, len(demos)


def mce_log_likelihood(mdp: TabularMDP, values: SoftValues | Any, demos) -> np.ndarray:
    """``sum_t log pi_t(a_t | s_t)`` of every demonstration, shape (n,).

    ``values`` is a :class:`SoftValues` or a reward ((S,) or (S, A)).
    """
    values = _as_values(mdp, values)
    times, states, sa, owner, n = _steps(mdp, demos)
    return _log_lik(mdp, values, times, states, sa, owner, n)


def _log_lik(mdp, values, times, states, sa, owner, n):
    V = values.values if values.finite else np.stack([values.values, values.values])
    t = times if values.finite else np.zeros_like(times)
    q = K.step_q(mdp.indptr, mdp.next_states, mdp.probs, values.reward, mdp.discount, V, t, sa)
    return np.bincount(owner, weights=q - V[t, states], minlength=n)


def mce_gradient(
    mdp: TabularMDP,
    reward: Any,
    demos,
    *,
    values: SoftValues | None = None,
    tol: float = 1e-12,
    parallel: bool | str = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Log-likelihood of each demonstration and its gradient with respect to the reward.

    Parameters
    ----------
    mdp : TabularMDP
    reward : array, shape (S,) or (S, A)
        Per-state or per-state-action reward (for example a neural network's output).
    demos : sequence of MDPTrajectory
    values : SoftValues, optional
        ``mce_values(mdp, reward)`` if already computed.

    Returns
    -------
    log_likelihood : array, shape (n,)
        ``sum_t log pi_t(a_t | s_t)`` of every demonstration.
    gradient : array, the shape of ``reward``
        ``d/d reward`` of ``sum_i log_likelihood[i]`` (the sum, not the mean), exact. Feed it to any
        autodiff model through its reward output, e.g. ``r.backward(-torch.as_tensor(g) / n)``.
    """
    r_in = np.asarray(reward, dtype=np.float64)
    if values is None:
        values = mce_values(mdp, r_in, parallel=parallel)
    times, states, sa, owner, n = _steps(mdp, demos)
    ll = _log_lik(mdp, values, times, states, sa, owner, n)
    S, A = mdp.n_states, mdp.n_actions
    demo_counts = np.bincount(sa, minlength=S * A).astype(np.float64)
    if mdp.horizon is None:
        mu = np.bincount(states, minlength=S).astype(np.float64)
        flow, _ = _flow_stationary(mdp, values, mu, demo_counts, tol, 1_000_000, parallel)
        grad = demo_counts - flow.ravel()
    else:
        H = mdp.horizon
        order = np.argsort(times, kind="stable")
        ptr = np.zeros(H + 2, np.int64)
        np.cumsum(np.bincount(times, minlength=H + 1), out=ptr[1:])
        ones = np.ones(order.size)
        _, counts = _forward_finite(
            mdp, values, ptr, states[order], ones, ptr[: H + 1], sa[order], ones, mdp.discount,
            False, parallel,
        )  # fmt: skip
        grad = demo_counts - counts
    grad = grad.reshape(S, A)
    if r_in.shape == (S,):
        return ll, grad.sum(axis=1)
    return ll, grad
