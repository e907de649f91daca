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

from hioc.planning.kernels import on_usable_threads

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

    def pick(self, nnz: int, parallel: bool | str = True):
        """The threaded build when it may pay, else the serial one.

        Large problems get a callable that decides at every call, as the graph engine's kernels do
        (:func:`hioc.planning.kernels.usable_threads`: threads only on cores that no other task is
        running on, from ``/proc/loadavg``'s running count): a threaded step waits for its slowest
        thread, and a thread sharing its core with a busy process makes every step wait (measured:
        2x slower threaded at load 8 on 2 cores). ``parallel="always"`` takes the threaded build
        on all of numba's threads whenever it has several.
        """
        threads = numba.get_num_threads() > 1
        if parallel == "always" and threads:
            return self.parallel
        if parallel and nnz >= PARALLEL_MIN_NNZ and threads:
            return self._on_usable_threads
        return self.serial

    def _on_usable_threads(self, *args):
        return on_usable_threads(self.parallel, self.serial, *args)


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


def _q_max(indptr, nxt, prob, r_sa, terminal, gamma, A, v_next, qbuf, m):
    """``Q - max_a Q`` (S*A,) into ``qbuf`` and the maximum per state into ``m`` (S,), one gather
    per transition. Terminal states get 0 and m = 0 (:func:`soft_finish` writes their value 0).

    The exp between this kernel and :func:`soft_finish` runs in numpy's vectorised loop (numba's
    scalar exp is libm's, several times slower).
    """
    S = terminal.size
    for s in prange(S):
        base = s * A
        if terminal[s]:
            for a in range(A):
                qbuf[base + a] = 0.0
            m[s] = 0.0
            continue
        best = -np.inf
        for a in range(A):
            q = _q(indptr, nxt, prob, r_sa, v_next, gamma, base + a)
            qbuf[base + a] = q
            if q > best:
                best = q
        m[s] = best
        for a in range(A):
            qbuf[base + a] -= best


q_max = _Dual(_q_max)


def _soft_finish(e, m, terminal, A, out):
    """``out[s] = m[s] + log sum_a e[s*A + a]`` (``e`` = exp of the shifted Q); 0 for terminals."""
    S = m.size
    for s in prange(S):
        if terminal[s]:
            out[s] = 0.0
            continue
        acc = 0.0
        for a in range(A):
            acc += e[s * A + a]
        out[s] = m[s] + np.log(acc)


soft_finish = _Dual(_soft_finish)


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


def _flow_logits(indptr, nxt, prob, r_sa, terminal, gamma, A, v_t, v_next, d, out):
    """``Q_t(s, a) - V_t(s)`` (log pi_t) into ``out`` (S*A,) where ``d[s] != 0``, else -inf."""
    S = terminal.size
    for s in prange(S):
        base = s * A
        if terminal[s] or d[s] == 0.0:
            for a in range(A):
                out[base + a] = -np.inf
            continue
        v = v_t[s]
        for a in range(A):
            out[base + a] = _q(indptr, nxt, prob, r_sa, v_next, gamma, base + a) - v


flow_logits = _Dual(_flow_logits)


def _flow_push(tptr, tsa, tprob, A, pi, d, counts, y, sa_idx, sa_w, decay, d_out):
    """One forward step: ``x = d * pi`` is added to ``counts``, ``y = x - m`` (the masses ``sa_w``
    at ``sa_idx`` removed) and ``d_out = decay * P^T y``."""
    S = d.size
    for s in prange(S):
        ds = d[s]
        for a in range(A):
            sa = s * A + a
            x = ds * pi[sa]
            counts[sa] += x
            y[sa] = x
    for k in range(sa_idx.size):
        y[sa_idx[k]] -= sa_w[k]
    for s in prange(S):
        d_out[s] = decay * _gather(tptr, tsa, tprob, y, s)


flow_push = _Dual(_flow_push)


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
