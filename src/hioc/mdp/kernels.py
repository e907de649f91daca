"""Compiled kernels of maximum causal entropy inference on tabular MDPs (numba).

Inputs are trusted (validated by :class:`hioc.mdp.TabularMDP` and the public functions). Conventions:

* ``indptr`` (S*A + 1,) int64, ``nxt`` (nnz,) int32, ``prob`` (nnz,) float64: the transition CSR,
  one row per state-action pair ``sa = s * A + a``; an empty row is an action not available in ``s``.
* ``tptr`` (S + 1,) int64, ``tsa`` (nnz,) int64, ``tprob`` (nnz,) float64: the same entries grouped by
  successor state (the transpose), so the forward pass gathers instead of scattering.
* ``r_sa`` (S*A,) float64 rewards, ``terminal`` (S,) bool. Terminal states take no action and have
  value 0; probability mass that reaches one leaves the process.

Every soft maximum is an online log-sum-exp (running maximum, rescaled sum), so no ``exp`` sees a
positive argument. Each threaded kernel also exists as a serial build, which the callers pick for small
inputs or one thread (waking threads costs more than the work there, and far more on a busy machine).
"""

from __future__ import annotations

import types

import numba
import numpy as np
from numba import njit, prange

PARALLEL_MIN_NNZ = 300_000
"""Problems with fewer non-zero transitions than this run the serial kernels."""


class _Dual:
    """A kernel compiled twice: threaded (``prange``) and serial, chosen per call."""

    def __init__(self, fn):
        self.parallel = njit(cache=True, parallel=True)(fn)
        serial = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_serial")
        serial.__qualname__ = fn.__qualname__ + "_serial"
        self.serial = njit(cache=True)(serial)
        self.__doc__ = fn.__doc__
        self.__name__ = fn.__name__

    def pick(self, nnz: int, parallel: bool = True):
        """The threaded build when it pays (large problem, several threads), else the serial one."""
        if parallel and nnz >= PARALLEL_MIN_NNZ and numba.get_num_threads() > 1:
            return self.parallel
        return self.serial


@njit(cache=True, inline="always")
def _q(indptr, nxt, prob, r_sa, v_next, gamma, sa):
    """Q(s, a) = r(s, a) + gamma * E[V(s') | s, a]; -inf for an unavailable action."""
    lo = indptr[sa]
    hi = indptr[sa + 1]
    if lo == hi:
        return -np.inf
    acc = 0.0
    for k in range(lo, hi):
        acc += prob[k] * v_next[nxt[k]]
    return r_sa[sa] + gamma * acc


@njit(cache=True, inline="always")
def _soft_max(indptr, nxt, prob, r_sa, v_next, gamma, A, s):
    """V(s) = log sum_a exp Q(s, a), one pass (online log-sum-exp)."""
    m = -np.inf
    acc = 0.0
    for a in range(A):
        q = _q(indptr, nxt, prob, r_sa, v_next, gamma, s * A + a)
        if q == -np.inf:
            continue
        if q > m:
            acc = acc * np.exp(m - q) + 1.0
            m = q
        else:
            acc += np.exp(q - m)
    return m + np.log(acc)


def _backward_finite(indptr, nxt, prob, r_sa, terminal, gamma, A, V):
    """Finite-horizon soft Bellman recursion in place: ``V[t] = softmax_a (r + gamma P V[t + 1])``.

    ``V`` (H + 1, S) holds the terminal values in ``V[H]``; rows ``H - 1`` down to 0 are written.
    """
    H = V.shape[0] - 1
    S = V.shape[1]
    for t in range(H - 1, -1, -1):
        v_next = V[t + 1]
        row = V[t]
        for s in prange(S):
            if terminal[s]:
                row[s] = 0.0
            else:
                row[s] = _soft_max(indptr, nxt, prob, r_sa, v_next, gamma, A, s)


backward_finite = _Dual(_backward_finite)


def _backup_sweep(indptr, nxt, prob, r_sa, terminal, gamma, A, v_in, v_out, change):
    """One Jacobi soft Bellman sweep ``v_out = T v_in``; returns the largest ``|v_out - v_in|``."""
    S = v_in.size
    for s in prange(S):
        if terminal[s]:
            v_out[s] = 0.0
        else:
            v_out[s] = _soft_max(indptr, nxt, prob, r_sa, v_in, gamma, A, s)
        d = v_out[s] - v_in[s]
        change[s] = d if d >= 0.0 else -d
    return change.max()


backup_sweep = _Dual(_backup_sweep)


def _q_values(indptr, nxt, prob, r_sa, terminal, gamma, A, v_next, q_out):
    """Q (S*A,) from the next step's values; -inf for unavailable actions and terminal states."""
    S = terminal.size
    for s in prange(S):
        for a in range(A):
            sa = s * A + a
            if terminal[s]:
                q_out[sa] = -np.inf
            else:
                q_out[sa] = _q(indptr, nxt, prob, r_sa, v_next, gamma, sa)


q_values = _Dual(_q_values)


@njit(cache=True, inline="always")
def _gather(tptr, tsa, tprob, y, s):
    """sum over the entries (sa -> s) of P(s | sa) * y[sa]."""
    acc = 0.0
    for k in range(tptr[s], tptr[s + 1]):
        acc += tprob[k] * y[tsa[k]]
    return acc


def _forward_finite(
    indptr, nxt, prob, tptr, tsa, tprob, r_sa, terminal, gamma, A, V, decay,
    s_ptr, s_idx, s_w, sa_ptr, sa_idx, sa_w, D, store, counts,
):  # fmt: skip
    """Time-varying forward pass under the policy ``pi_t = exp(Q_t - V_t)``.

    ``d_t`` starts at zero; at every step ``t`` the state masses ``s_w[s_ptr[t]:s_ptr[t+1]]`` are added
    at ``s_idx``, the state-action flow ``x_t = d_t * pi_t`` is added to ``counts`` (S*A,), the masses
    ``sa_w`` are subtracted from it at ``sa_idx``, and ``d_{t+1} = decay * P^T (x_t - m_t)``.
    ``s_ptr`` has H + 2 entries (masses may also arrive at t = H). With ``store``, ``D[t] = d_t``
    for t = 0..H; otherwise ``D`` (1, S) receives ``d_H``.
    """
    H = V.shape[0] - 1
    S = terminal.size
    d = np.zeros(S)
    y = np.zeros(S * A)
    for t in range(H + 1):
        for k in range(s_ptr[t], s_ptr[t + 1]):
            d[s_idx[k]] += s_w[k]
        if store:
            D[t, :] = d
        if t == H:
            break
        v_t = V[t]
        v_next = V[t + 1]
        for s in prange(S):
            ds = d[s]
            for a in range(A):
                sa = s * A + a
                if terminal[s] or ds == 0.0:
                    y[sa] = 0.0
                    continue
                q = _q(indptr, nxt, prob, r_sa, v_next, gamma, sa)
                if q == -np.inf:
                    y[sa] = 0.0
                    continue
                x = ds * np.exp(q - v_t[s])
                counts[sa] += x
                y[sa] = x
        for k in range(sa_ptr[t], sa_ptr[t + 1]):
            y[sa_idx[k]] -= sa_w[k]
        for s in prange(S):
            d[s] = decay * _gather(tptr, tsa, tprob, y, s)
    if not store:
        D[0, :] = d


forward_finite = _Dual(_forward_finite)


def _flow_sweep(tptr, tsa, tprob, pi, A, mu, m_sa, decay, d_in, d_out, y, change):
    """One Jacobi sweep of the stationary forward equation ``d = mu + decay * P^T (d * pi - m)``.

    Returns the L1 norm of the change.
    """
    S = d_in.size
    for s in prange(S):
        for a in range(A):
            sa = s * A + a
            y[sa] = d_in[s] * pi[sa] - m_sa[sa]
    for s in prange(S):
        d_out[s] = mu[s] + decay * _gather(tptr, tsa, tprob, y, s)
        diff = d_out[s] - d_in[s]
        change[s] = diff if diff >= 0.0 else -diff
    return change.sum()


flow_sweep = _Dual(_flow_sweep)


@njit(cache=True)
def transpose(indptr, nxt, prob, S):
    """Entries of the transition CSR grouped by successor: ``(tptr, tsa, tprob)``."""
    nnz = nxt.size
    tptr = np.zeros(S + 1, dtype=np.int64)
    for k in range(nnz):
        tptr[nxt[k] + 1] += 1
    for s in range(S):
        tptr[s + 1] += tptr[s]
    fill = tptr[:-1].copy()
    tsa = np.empty(nnz, dtype=np.int64)
    tprob = np.empty(nnz, dtype=np.float64)
    for sa in range(indptr.size - 1):
        for k in range(indptr[sa], indptr[sa + 1]):
            j = fill[nxt[k]]
            tsa[j] = sa
            tprob[j] = prob[k]
            fill[nxt[k]] = j + 1
    return tptr, tsa, tprob


@njit(cache=True)
def step_q(indptr, nxt, prob, r_sa, gamma, V, times, sa):
    """Q_t(s, a) of a list of steps: ``r[sa] + gamma * E[V[t + 1] | sa]`` for each (times, sa)."""
    out = np.empty(sa.size)
    for i in range(sa.size):
        out[i] = _q(indptr, nxt, prob, r_sa, V[times[i] + 1], gamma, sa[i])
    return out


@njit(cache=True)
def sample_successors(indptr, nxt, prob, sa, u):
    """Successor of each ``sa[i]`` drawn by inverting its row's distribution at ``u[i]`` in [0, 1)."""
    out = np.empty(sa.size, dtype=np.int64)
    for i in range(sa.size):
        lo, hi = indptr[sa[i]], indptr[sa[i] + 1]
        acc = 0.0
        k = lo
        while k < hi - 1:
            acc += prob[k]
            if u[i] < acc:
                break
            k += 1
        out[i] = nxt[k]
    return out
