"""Compiled kernels of the soft Riccati pass, the forward moments and the sampler (numba).

The matrices are small (22 x 22 states, 7 x 7 action blocks for 7 joints), where numpy's per-call
overhead and a shared machine's BLAS threads cost more than the arithmetic; these loops run
single-threaded with no allocation per step. The dynamics ``F = [B, A]`` enter as their nonzero
entries ``(rows, cols, vals)`` (43 for 7 joints, against 22 x 29 dense), so ``F^T P F`` costs
O(d nnz) instead of O(d^2 m). Shapes: ``d = 3n + 1`` states, ``m = n + d`` entries of ``[a; s]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["backward", "forward_moments", "sample_forward"]


@njit(cache=True)
def backward(theta, P_T, wp_index, wp_terms, rows, cols, vals, n, const):  # pragma: no cover
    """Soft Riccati backward pass (see :func:`hioc.lqr.riccati.soft_riccati`).

    ``wp_index`` (T,) holds for every step the index into ``wp_terms`` (k, d, d) of the waypoint
    penalty added to ``V_t`` or -1. Returns ``K (T, n, d)``, ``N (T, n, n)``, ``P (T+1, d, d)``,
    the step whose ``G_aa`` failed (-1 if none) and that step's smallest Cholesky pivot squared.
    """
    T = wp_index.shape[0]
    d = P_T.shape[0]
    m = n + d
    nnz = rows.shape[0]
    K = np.zeros((T, n, d))
    N = np.zeros((T, n, n))
    P = np.zeros((T + 1, d, d))
    for r in range(d):
        for c in range(d):
            P[T, r, c] = P_T[r, c]
    W = np.empty((d, m))
    G = np.empty((m, m))
    L = np.empty((n, n))
    Li = np.empty((n, n))
    Y = np.empty((n, d))
    for t in range(T - 1, -1, -1):
        Pn = P[t + 1]
        # W = P F, G = Theta + F^T W
        for r in range(d):
            for c in range(m):
                W[r, c] = 0.0
        for e in range(nnz):
            i, j, v = rows[e], cols[e], vals[e]
            for r in range(d):
                W[r, j] += Pn[r, i] * v
        for r in range(m):
            for c in range(m):
                G[r, c] = theta[r, c]
        for e in range(nnz):
            i, j, v = rows[e], cols[e], vals[e]
            for c in range(m):
                G[j, c] += v * W[i, c]
        # Cholesky of G_aa (symmetrised), with a relative pivot floor
        gmax = 0.0
        for i in range(n):
            gmax = max(gmax, abs(G[i, i]))
        for i in range(n):
            for j in range(i + 1):
                s = 0.5 * (G[i, j] + G[j, i])
                for k in range(j):
                    s -= L[i, k] * L[j, k]
                if i == j:
                    if not (s > 1e-13 * gmax) or not math.isfinite(s):
                        return K, N, P, t, s
                    L[i, i] = math.sqrt(s)
                else:
                    L[i, j] = s / L[j, j]
            for j in range(i + 1, n):
                L[i, j] = 0.0
        # Li = L^-1 (lower), Y = Li G_as
        for i in range(n):
            for j in range(n):
                Li[i, j] = 0.0
        for j in range(n):
            Li[j, j] = 1.0 / L[j, j]
            for i in range(j + 1, n):
                s = 0.0
                for k in range(j, i):
                    s -= L[i, k] * Li[k, j]
                Li[i, j] = s / L[i, i]
        for i in range(n):
            for c in range(d):
                s = 0.0
                for k in range(i + 1):
                    s += Li[i, k] * G[k, n + c]
                Y[i, c] = s
        # K = -L^-T Y = -Li^T Y, N = Li^T / sqrt 2
        for i in range(n):
            for c in range(d):
                s = 0.0
                for k in range(i, n):
                    s += Li[k, i] * Y[k, c]
                K[t, i, c] = -s
            for j in range(n):
                N[t, i, j] = Li[j, i] / math.sqrt(2.0)
        # V = G_ss - Y^T Y (+ log det term, + waypoint), symmetric
        logdet = 0.0
        for i in range(n):
            logdet += math.log(L[i, i])
        Pt = P[t]
        w = wp_index[t]
        for r in range(d):
            for c in range(r, d):
                s = 0.5 * (G[n + r, n + c] + G[n + c, n + r])
                for k in range(n):
                    s -= Y[k, r] * Y[k, c]
                if w >= 0:
                    s += 0.5 * (wp_terms[w, r, c] + wp_terms[w, c, r])
                Pt[r, c] = s
                Pt[c, r] = s
        Pt[d - 1, d - 1] += logdet - const
    return K, N, P, -1, 0.0


@njit(cache=True)
def forward_moments(K, N, s0, rows, cols, vals):  # pragma: no cover
    """Exact state means and covariances, and ``sum_t E[x_t x_t^T]`` (x = [a; s], t < T).

    ``Cov[x_t] = J_t Cov[s_t] J_t^T + diag(N_t N_t^T, 0)``, ``J_t = [K_t; I]``;
    ``Cov[s_{t+1}] = F Cov[x_t] F^T`` and ``E[s_{t+1}] = F J_t E[s_t]``.
    """
    T, n, d = K.shape
    m = n + d
    nnz = rows.shape[0]
    mean = np.zeros((T + 1, d))
    cov = np.zeros((T + 1, d, d))
    ex = np.zeros((m, m))
    X = np.empty((m, m))
    mx = np.empty(m)
    KC = np.empty((n, d))
    Wc = np.empty((m, d))
    for c in range(d):
        mean[0, c] = s0[c]
    for t in range(T):
        C = cov[t]
        Kt = K[t]
        for i in range(n):
            s = 0.0
            for c in range(d):
                s += Kt[i, c] * mean[t, c]
            mx[i] = s
        for c in range(d):
            mx[n + c] = mean[t, c]
        for i in range(n):
            for c in range(d):
                s = 0.0
                for k in range(d):
                    s += Kt[i, k] * C[k, c]
                KC[i, c] = s
        for i in range(n):
            for j in range(i + 1):
                s = 0.0
                for c in range(d):
                    s += KC[i, c] * Kt[j, c]
                for k in range(n):
                    s += N[t, i, k] * N[t, j, k]
                X[i, j] = s
                X[j, i] = s
            for c in range(d):
                X[i, n + c] = KC[i, c]
                X[n + c, i] = KC[i, c]
        for r in range(d):
            for c in range(d):
                X[n + r, n + c] = C[r, c]
        for i in range(m):
            for j in range(m):
                ex[i, j] += X[i, j] + mx[i] * mx[j]
        # Cov[s_{t+1}] = F X F^T: Wc = X F^T (m, d), then F Wc
        for r in range(m):
            for c in range(d):
                Wc[r, c] = 0.0
        for e in range(nnz):
            i, j, v = rows[e], cols[e], vals[e]
            for r in range(m):
                Wc[r, i] += X[r, j] * v
            mean[t + 1, i] += v * mx[j]
        Cn = cov[t + 1]
        for e in range(nnz):
            i, j, v = rows[e], cols[e], vals[e]
            for c in range(d):
                Cn[i, c] += v * Wc[j, c]
        for r in range(d):
            for c in range(r + 1, d):
                s = 0.5 * (Cn[r, c] + Cn[c, r])
                Cn[r, c] = s
                Cn[c, r] = s
    return mean, cov, ex


@njit(cache=True)
def sample_forward(K, N, s0, rows, cols, vals, z):  # pragma: no cover
    """Trajectories ``(T+1, n, m)`` of the policy ``a_t = K_t s_t + N_t z_t``, ``z`` (T, n, m).

    Samples are the innermost (contiguous) axis, so every update is a vector loop over them.
    """
    T, n, d = K.shape
    M = z.shape[2]
    nnz = rows.shape[0]
    out = np.empty((T + 1, n, M))
    x = np.empty((n + d, M))  # [a_t; s_t] of every sample
    for c in range(d):
        for q in range(M):
            x[n + c, q] = s0[c]
    for i in range(n):
        for q in range(M):
            out[0, i, q] = s0[i]
    for t in range(T):
        for i in range(n):
            a = x[i]
            for q in range(M):
                a[q] = 0.0
            for c in range(d):
                k = K[t, i, c]
                if k != 0.0:
                    sc = x[n + c]
                    for q in range(M):
                        a[q] += k * sc[q]
            for j in range(i, n):
                v = N[t, i, j]
                zj = z[t, j]
                for q in range(M):
                    a[q] += v * zj[q]
            for q in range(M):
                out[t + 1, i, q] = a[q]
        # s_{t+1} = F [a; s], written over the state rows once the old state has been read
        s_new = np.zeros((d, M))
        for e in range(nnz):
            v = vals[e]
            src = x[cols[e]]
            dst = s_new[rows[e]]
            for q in range(M):
                dst[q] += v * src[q]
        for c in range(d):
            for q in range(M):
                x[n + c, q] = s_new[c, q]
    return out
