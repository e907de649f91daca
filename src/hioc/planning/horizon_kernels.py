"""The finite horizon in linear form: the kernels of :mod:`hioc.planning.soft`'s ``Z_h = W Z_{h-1}``
and of the forward pass on it (see :func:`hioc.planning.soft.soft_cost_to_go`). Inputs trusted, as
in :mod:`hioc.planning.kernels` (which still finds them as ``kernels.NAME``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from hioc.planning.fastmath import neg_log
from hioc.planning.kernels import threaded

# ------------------------------------------------------------- the finite horizon in linear form
# Z_h(s) = sum over paths of at most h edges from s to the goal of exp(-C(path)) = exp(-V_h(s))
# satisfies Z_h(s) = sum_{e=(s,t)} w_e Z_{h-1}(t) with w_e = exp(-c_e), Z_h(goal) = 1: multiply-adds
# only, where the log-space recursion takes an exp per edge and a log per node at every step. Used
# where every finite Z_h stays a normal float (see hioc.planning.soft).


PADDED_MIN_STEPS = 8
"""Steps a finite-horizon kernel call must run to pay for copying its graph into padded rows."""

PADDED_MAX_FILL = 1.25
"""Padded rows are used while ``N x (longest row) <= PADDED_MAX_FILL x E`` (near-constant degree)."""


@njit(cache=True)
def padded_rows(indptr, cols, values, fill_col):
    """The CSR ``(indptr, cols, values)`` as padded rows (ELLPACK): ``(cols (N, K), values (N, K))``
    with ``K`` the longest row, each row's entries in order and then ``fill_col`` with value 0; or
    two empty arrays where that would take more than :data:`PADDED_MAX_FILL` times the entries.

    A loop over a row of fixed length ``K`` runs faster than one over rows of varying length (on
    issue 9's five-action grid, 4.8 edges a node, the finite-horizon steps take 30% less time)."""
    n = indptr.size - 1
    width = 0
    for i in range(n):
        width = max(width, indptr[i + 1] - indptr[i])
    if width == 0 or n * width > PADDED_MAX_FILL * cols.size:
        return np.empty((0, 0), dtype=cols.dtype), np.empty((0, 0))
    out_cols = np.full((n, width), fill_col, dtype=cols.dtype)
    out_values = np.zeros((n, width))
    for i in range(n):
        for j in range(indptr[i], indptr[i + 1]):
            out_cols[i, j - indptr[i]] = cols[j]
            out_values[i, j - indptr[i]] = values[j]
    return out_cols, out_values


@njit(cache=True)
def unpad_rows(indptr, padded, out):
    """``out[j] += padded[i, j - indptr[i]]`` for every entry j of row i: back to the CSR's order."""
    for i in range(indptr.size - 1):
        for j in range(indptr[i], indptr[i + 1]):
            out[j] += padded[i, j - indptr[i]]


def linear_steps(indptr, heads, weights, goal, z, first, last):
    """``z[h] = W z[h - 1]`` (goal: 1) for ``h = first .. last - 1``: the backward recursion.

    On padded rows (:func:`padded_rows`, padding: the goal with weight 0, so every sum is the same
    to the bit) where the graph's degree is near-constant and the call runs enough steps."""
    if last - first >= PADDED_MIN_STEPS:
        cols, vals = padded_rows(indptr, heads, weights, goal)
        if cols.size:
            padded_linear_steps.sized(cols.size, cols, vals, goal, z, first, last)
            return
    csr_linear_steps(indptr, heads, weights, goal, z, first, last)


@threaded
def padded_linear_steps(cols, vals, goal, z, first, last):
    """:func:`linear_steps` on padded rows ``cols, vals`` (N, K)."""
    n, width = cols.shape
    for h in range(first, last):
        src = z[h - 1]
        dst = z[h]
        for s in prange(n):
            acc = 0.0
            for q in range(width):
                acc += vals[s, q] * src[cols[s, q]]
            dst[s] = 1.0 if s == goal else acc


@threaded
def csr_linear_steps(indptr, heads, weights, goal, z, first, last):
    """:func:`linear_steps` on the CSR."""
    n = indptr.size - 1
    for h in range(first, last):
        src = z[h - 1]
        dst = z[h]
        for s in prange(n):
            if s == goal:
                dst[s] = 1.0
            else:
                acc = 0.0
                for e in range(indptr[s], indptr[s + 1]):
                    acc += weights[e] * src[heads[e]]
                dst[s] = acc


@threaded
def linear_visit_steps(rev_indptr, rev_edges, rev_tails, weights, goal, by_h, first, last, buf, k,
                       zbuf, edge_visits):  # fmt: skip
    """Steps ``h = first, first - 1, ..., last + 1`` of the forward pass in linear form.

    As :func:`visit_steps`, with the policy ``pi_h(e) = w_e Z_{h-1}(v) / Z_h(u)``, ``Z = exp(-V)``:
    every step takes an ``exp`` per node (``zbuf`` (3, N): ``D_h / Z_h``, ``Z_h`` and ``Z_{h-1}``)
    instead of one per edge, and two multiplies per edge.
    """
    n = rev_indptr.size - 1
    ratio = zbuf[0]
    z_tail = zbuf[1]
    z_head = zbuf[2]
    v_first = by_h[first]
    for u in prange(n):
        z_tail[u] = np.exp(-v_first[u])
    for h in range(first, last, -1):
        v_head = by_h[h - 1]
        occ = buf[k % 2]
        nxt = buf[(k + 1) % 2]
        for u in prange(n):
            du = occ[u]
            ratio[u] = 0.0 if (du == 0.0 or u == goal) else du / z_tail[u]
            z_head[u] = np.exp(-v_head[u])
        for v in prange(n):
            acc = 0.0
            zv = z_head[v]
            if zv != 0.0:
                for j in range(rev_indptr[v], rev_indptr[v + 1]):
                    q = ratio[rev_tails[j]]
                    if q != 0.0:
                        e = rev_edges[j]
                        p = q * weights[e] * zv
                        edge_visits[e] += p
                        acc += p
            nxt[v] = 0.0 if v == goal else acc
        z_tail, z_head = z_head, z_tail  # this step's Z_{h-1} is the next step's Z_h
        k += 1


KEEP_Z_BYTES = 1 << 26
"""The finite horizon in linear form keeps its ``Z_h`` rows (beside ``V_h``) up to this size (64 MB),
so the forward pass needs no ``exp`` at all (:func:`linear_ratio_steps`); larger problems take an
``exp`` per node and step instead (:func:`linear_visit_steps`) rather than twice the memory."""


@threaded
def padded_ratio_steps(tails, weights, goal, z, first, last, buf, k, visits):
    """:func:`linear_ratio_steps` on padded in-edge rows ``tails, weights, visits`` (N, K)
    (:func:`padded_rows` with the goal as padding: its ratio is 0)."""
    n, width = tails.shape
    for h in range(first, last, -1):
        ratio = buf[k % 2]
        nxt = buf[(k + 1) % 2]
        z_head = z[h - 1]
        for v in prange(n):
            zv = z_head[v]
            acc = 0.0
            for q in range(width):
                a = weights[v, q] * ratio[tails[v, q]]
                acc += a
                visits[v, q] += a * zv
            nxt[v] = acc if zv != 0.0 and v != goal else 0.0
        k += 1


@threaded
def linear_ratio_steps(rev_indptr, rev_tails, rev_weights, goal, z, first, last, buf, k,
                       rev_visits):  # fmt: skip
    """Steps ``h = first, first - 1, ..., last + 1`` of the forward pass in linear form, on ``Z``.

    With ``R_h = D_h / Z_h`` (occupancy over partition function; 0 where ``Z_h = 0``, where no mass
    can be) the policy ``pi_h(e) = w_e Z_{h-1}(v) / Z_h(u)`` of ``e = (u, v)`` gives the flow
    ``D_h(u) pi_h(e) = R_h(u) w_e Z_{h-1}(v)`` and ``R_{h-1}(v) = sum_{e into v} w_e R_h(u)``: a
    weighted sum over in-edges, no ``exp`` and no division. ``buf[k % 2]`` holds ``R_first`` (goal:
    0), ``z`` (H + 1, N) the ``Z_h`` rows, ``rev_weights`` and ``rev_visits`` (E,) are in in-edge
    order (``rev_weights = w[rev_edges]``; the flows are added to ``rev_visits``).
    """
    n = rev_indptr.size - 1
    for h in range(first, last, -1):
        ratio = buf[k % 2]
        nxt = buf[(k + 1) % 2]
        z_head = z[h - 1]
        for v in prange(n):
            zv = z_head[v]
            acc = 0.0
            for j in range(rev_indptr[v], rev_indptr[v + 1]):
                a = rev_weights[j] * ratio[rev_tails[j]]
                acc += a
                rev_visits[j] += a * zv
            nxt[v] = acc if zv != 0.0 and v != goal else 0.0
        k += 1


@njit(cache=True, error_model="numpy")
def values_from_z(z):
    """``z <- -log z`` in place (``inf`` where ``z = 0``); returns the largest ``z`` seen.

    The logs by :func:`hioc.planning.fastmath.neg_log` (SIMD; S = 400, H = 100: 200 -> ~70 us)."""
    hi = 0.0
    for i in range(z.shape[0]):
        row = z[i]
        for j in range(row.size):
            hi = row[j] if row[j] > hi else hi
        for j in range(row.size):
            row[j] = neg_log(row[j])
    return hi
