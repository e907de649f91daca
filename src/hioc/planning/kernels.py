"""Compiled kernels of the inference engine (numba). Inputs are trusted, already validated.

Conventions: ``indptr`` (N+1,) int64 and ``heads`` (E,) int32 are the forward CSR; ``rev_indptr``,
``rev_edges``, ``rev_tails`` the reverse CSR (see :attr:`hioc.Graph.reverse`). Values are float64,
``inf`` marks nodes that cannot reach the goal. Every soft minimum is shifted by the hard minimum of its
terms, so no ``exp`` ever sees a positive argument.
"""

from __future__ import annotations

import os
import types

import numba
import numpy as np
from numba import njit, prange

_INF = np.inf

PARALLEL_MIN_SIZE = 200_000
"""Inputs smaller than this (largest one-dimensional array) run the serial build of a threaded
kernel: waking the threads costs more than the work, and far more on a busy machine."""


def _running_tasks() -> int:
    """Tasks running or runnable on the machine right now (the reading one included), from the
    fourth field of ``/proc/loadavg``; where that is unavailable, the one-minute load average + 1."""
    try:
        with open("/proc/loadavg", "rb") as f:
            return int(f.read().split()[3].split(b"/")[0])
    except (OSError, ValueError, IndexError):
        try:
            return int(os.getloadavg()[0]) + 1
        except OSError:
            return 1


def usable_threads() -> int:
    """Threads a kernel may use now: numba's thread count, capped by the cores no other task holds.

    A threaded pass waits at its end for its slowest thread; a thread that shares its core with
    another busy task runs a fraction of the time, and every pass then waits for it to be scheduled
    (on 2 cores with one busy, a threaded finite-horizon solve took 8x the serial time). So a core
    some other task is using is not counted: with every other core busy, kernels run serially.
    """
    cores = os.cpu_count() or 1
    idle = cores - max(0, _running_tasks() - 1)
    return max(1, min(numba.get_num_threads(), idle))


def on_usable_threads(parallel, serial, *args):
    """``parallel(*args)`` on the threads :func:`usable_threads` grants now (numba's thread count
    restored after), or ``serial(*args)`` where it grants one thread."""
    threads = usable_threads()
    if threads <= 1:
        return serial(*args)
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        return parallel(*args)
    finally:
        numba.set_num_threads(before)


def chunks_on_threads(kernel, n: int, *args, min_chunk: int = 256) -> None:
    """``kernel(lo, hi, *args)`` over ``range(n)`` in contiguous chunks, one per thread that
    :func:`usable_threads` grants now (at most one per ``min_chunk`` items); the caller's thread
    runs the first chunk. ``kernel`` must be a serial ``njit(nogil=True)`` function that writes
    only its own rows of the output: the threads run it at once outside the GIL.

    Against a ``parallel=True`` build this compiles a third as long (numba's parfor lowering costs
    2-3 CPU s a kernel) and, like :func:`on_usable_threads`, leaves busy cores alone."""
    threads = min(usable_threads(), max(1, n // min_chunk)) if n > 0 else 1
    if threads <= 1:
        kernel(0, n, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    bounds = np.linspace(0, n, threads + 1).astype(np.int64)
    with ThreadPoolExecutor(threads - 1) as pool:
        rest = [pool.submit(kernel, int(bounds[i]), int(bounds[i + 1]), *args)
                for i in range(1, threads)]  # fmt: skip
        kernel(int(bounds[0]), int(bounds[1]), *args)
        for f in rest:
            f.result()


class _Threaded:
    """A kernel compiled twice, threaded (``prange`` over threads) and serial, picked per call.

    The threaded build runs only for inputs of at least :data:`PARALLEL_MIN_SIZE` (largest
    one-dimensional array) and only on the threads :func:`usable_threads` grants at the call.
    """

    def __init__(self, fn):
        self.parallel = njit(cache=True, parallel=True)(fn)
        serial = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_serial")
        serial.__qualname__ = fn.__qualname__ + "_serial"  # its own on-disk cache entry
        serial.__doc__ = fn.__doc__
        self.serial = njit(cache=True)(serial)
        self.__doc__ = fn.__doc__
        self.__name__ = fn.__name__

    def __call__(self, *args):
        size = max((a.size for a in args if isinstance(a, np.ndarray) and a.ndim == 1), default=0)
        return self.sized(size, *args)

    def sized(self, size, *args):
        """The call, threaded or not as for inputs of ``size`` (for kernels on 2-D arrays)."""
        if size >= PARALLEL_MIN_SIZE:
            return on_usable_threads(self.parallel, self.serial, *args)
        return self.serial(*args)


def threaded(fn):
    return _Threaded(fn)


@njit(cache=True, inline="always")
def _row_min(indptr, heads, costs, values, s):
    """min over the out-edges e = (s, t) of c_e + values[t] (``inf`` for none)."""
    m = _INF
    for e in range(indptr[s], indptr[s + 1]):
        x = costs[e] + values[heads[e]]
        if x < m:
            m = x
    return m


@njit(cache=True, inline="always")
def _row_weight(indptr, heads, costs, values, s, m):
    """sum over the out-edges e = (s, t) of exp(m - (c_e + values[t])), for the row minimum m."""
    acc = 0.0
    for e in range(indptr[s], indptr[s + 1]):
        acc += np.exp(m - (costs[e] + values[heads[e]]))
    return acc


@njit(cache=True, inline="always")
def _softmin_out(indptr, heads, costs, values, s):
    """softmin over the out-edges e = (s, t) of c_e + values[t] (numba-inlined helper)."""
    m = _row_min(indptr, heads, costs, values, s)
    if m == _INF:
        return _INF
    return m - np.log(_row_weight(indptr, heads, costs, values, s, m))


@njit(cache=True)
def tree_accumulate(order, next_node, next_edge, edge_values, out):
    """``out[s] = edge_values[next_edge[s]] + out[next_node[s]]`` for s in ``order`` (goal first: 0)."""
    k = edge_values.shape[1]
    goal = order[0]
    for j in range(k):
        out[goal, j] = 0.0
    for i in range(1, order.size):
        s = order[i]
        e = next_edge[s]
        t = next_node[s]
        for j in range(k):
            out[s, j] = edge_values[e, j] + out[t, j]


@njit(cache=True, inline="always")
def _soft_update_range(indptr, heads, costs, order, goal, values, lo, hi):
    """Gauss-Seidel soft Bellman updates of ``order[lo:hi]`` in place; returns max |change|."""
    delta = 0.0
    for i in range(lo, hi):
        s = order[i]
        if s == goal:
            continue
        new = _softmin_out(indptr, heads, costs, values, s)
        old = values[s]
        if new != old:
            d = abs(new - old)
            if d > delta:
                delta = d
        values[s] = new
    return delta


@njit(cache=True)
def soft_sweep_serial(indptr, heads, costs, order, goal, values):
    """One Gauss-Seidel soft Bellman sweep over ``order`` in place; returns max |change|."""
    return _soft_update_range(indptr, heads, costs, order, goal, values, 0, order.size)


@njit(cache=True, parallel=True)
def soft_sweep_parallel(indptr, heads, costs, order, goal, values, block, n_threads):
    """Asynchronous Gauss-Seidel sweep: threads take interleaved blocks of ``order``.

    Each thread updates its nodes in place and reads the freshest values others have written
    (chaotic relaxation). The soft Bellman operator is monotone, so this converges to the same fixed
    point as the serial sweep; all threads advance through ``order`` at the same pace, which keeps
    nearly the serial sweep's propagation per sweep. Returns max |change|.
    """
    n = order.size
    n_blocks = (n + block - 1) // block
    deltas = np.zeros(n_threads)
    for t in prange(n_threads):
        d_t = 0.0
        for b in range(t, n_blocks, n_threads):
            d = _soft_update_range(
                indptr, heads, costs, order, goal, values, b * block, min(n, (b + 1) * block)
            )
            if d > d_t:
                d_t = d
        deltas[t] = d_t
    return deltas.max()


@threaded
def soft_sweeps_jacobi(indptr, heads, costs, goal, by_h, first, last):
    """Synchronous sweeps ``by_h[h] = B(by_h[h - 1])`` for ``h = first .. last - 1``: the
    finite-horizon recursion, several steps a call so that short steps cost no dispatch each."""
    n = indptr.size - 1
    for h in range(first, last):
        src = by_h[h - 1]
        dst = by_h[h]
        for s in prange(n):
            if s == goal:
                dst[s] = 0.0
            else:
                dst[s] = _softmin_out(indptr, heads, costs, src, s)


@threaded
def hard_sweep_jacobi(indptr, heads, costs, goal, src, dst, choice):
    """Min-plus sweep ``dst(s) = min_e c_e + src(t)`` with the argmin edge in ``choice`` (-1: none)."""
    n = indptr.size - 1
    for s in prange(n):
        if s == goal:
            dst[s] = 0.0
            choice[s] = -1
            continue
        best = _INF
        arg = -1
        for e in range(indptr[s], indptr[s + 1]):
            x = costs[e] + src[heads[e]]
            if x < best:
                best = x
                arg = e
        dst[s] = best
        choice[s] = arg


@threaded
def edge_policy(indptr, heads, costs, goal, v_head, out):
    """``out[e] = exp(-(c_e + v_head[t])) / sum_{e'=(s,t')} exp(-(c_e' + v_head[t']))``, e = (s, t).

    The probability of edge e given its tail s, normalised per row (so that rows sum to one even
    where ``v_head`` is converged only to a tolerance). Zero rows for the goal and for nodes that
    cannot reach it.
    """
    n = indptr.size - 1
    for s in prange(n):
        lo = indptr[s]
        hi = indptr[s + 1]
        m = _row_min(indptr, heads, costs, v_head, s)
        if s == goal or m == _INF:
            for e in range(lo, hi):
                out[e] = 0.0
            continue
        acc = 0.0
        for e in range(lo, hi):
            p = np.exp(m - (costs[e] + v_head[heads[e]]))
            out[e] = p
            acc += p
        for e in range(lo, hi):
            out[e] /= acc


@njit(cache=True)
def visit_sweep(rev_indptr, rev_pi, rev_tails, p0, order, visits):
    """One Gauss-Seidel pass of ``D(v) = p0(v) + sum_{e=(u,v)} D(u) pi_e`` over ``order`` in place.

    ``rev_pi`` holds the edge policy in reverse-CSR order. Returns max |change|.
    """
    delta = 0.0
    for i in range(order.size):
        v = order[i]
        acc = p0[v]
        for j in range(rev_indptr[v], rev_indptr[v + 1]):
            acc += visits[rev_tails[j]] * rev_pi[j]
        d = abs(acc - visits[v])
        if d > delta:
            delta = d
        visits[v] = acc
    return delta


@threaded
def visit_steps(rev_indptr, rev_edges, rev_tails, costs, goal, by_h, first, last, buf, k,
                edge_visits):  # fmt: skip
    """Steps ``h = first, first - 1, ..., last + 1`` of the finite-horizon forward pass.

    Step ``h`` moves the occupancy from ``buf[k % 2]`` into ``buf[(k + 1) % 2]`` (``k`` counts the
    steps taken before, so the two rows swap roles every step) with ``v_tail = by_h[h]`` and
    ``v_head = by_h[h - 1]``, and adds every edge's flow to ``edge_visits``. The goal never sends
    mass: what reaches it leaves the occupancy.
    """
    n = rev_indptr.size - 1
    for h in range(first, last, -1):
        v_tail = by_h[h]
        v_head = by_h[h - 1]
        occ = buf[k % 2]
        nxt = buf[(k + 1) % 2]
        for v in prange(n):
            acc = 0.0
            vh = v_head[v]
            if vh != _INF:
                for j in range(rev_indptr[v], rev_indptr[v + 1]):
                    u = rev_tails[j]
                    du = occ[u]
                    if du != 0.0 and u != goal:
                        e = rev_edges[j]
                        p = du * np.exp(v_tail[u] - costs[e] - vh)
                        edge_visits[e] += p
                        acc += p
            nxt[v] = 0.0 if v == goal else acc
        k += 1


@njit(cache=True)
def sample_step(indptr, heads, costs, v_head, nodes, uniforms, out_edges):
    """Draw the next edge of every walker at ``nodes`` by inverse CDF over its out-edges.

    The probability of e = (s, t) is proportional to ``exp(-(c_e + v_head[t]))`` (normalised per row).
    """
    for i in range(nodes.size):
        s = nodes[i]
        lo = indptr[s]
        hi = indptr[s + 1]
        m = _row_min(indptr, heads, costs, v_head, s)
        r = uniforms[i] * _row_weight(indptr, heads, costs, v_head, s, m)
        acc = 0.0
        chosen = -1
        for e in range(lo, hi):
            x = costs[e] + v_head[heads[e]]
            if x == _INF:
                continue
            acc += np.exp(m - x)
            chosen = e
            if r < acc:
                break
        out_edges[i] = chosen


# ------------------------------------------------------------------ the linear (scaled-Z) formulation
# With the hard cost-to-go J, write Z(s) = exp(-J(s)) y(s). The soft Bellman equation becomes linear,
#     y(s) = sum_{e=(s,t)} a_e y(t),   a_e = exp(J(s) - c_e - J(t)) in (0, 1],   y(goal) = 1,
# and y(s) = exp(J(s) - V(s)) >= 1. The coefficients need one exp per edge once; each sweep after that
# is pure multiply-adds. Nodes are renumbered by increasing J (the goal is 0), so a sweep streams
# through memory and every node sees fresh values of the nodes closer to the goal.


@threaded
def ordered_row_counts(indptr, heads, order, rank, counts):
    """Number of out-edges of every ordered node whose head reaches the goal (goal row: 0)."""
    for i in prange(order.size):
        s = order[i]
        n = 0
        if i > 0:
            for e in range(indptr[s], indptr[s + 1]):
                if rank[heads[e]] >= 0:
                    n += 1
        counts[i] = n


@threaded
def ordered_fill(indptr, heads, costs, order, rank, hard, new_indptr, new_heads, new_edges, coef):
    """Fill the renumbered CSR: heads as ranks, original edge ids, and the coefficients a_e."""
    for i in prange(1, order.size):
        s = order[i]
        pos = new_indptr[i]
        js = hard[s]
        for e in range(indptr[s], indptr[s + 1]):
            t = heads[e]
            r = rank[t]
            if r >= 0:
                new_heads[pos] = r
                new_edges[pos] = e
                coef[pos] = np.exp(js - costs[e] - hard[t])
                pos += 1


@threaded
def ordered_coef(indptr, heads, edges, costs, phi, coef):
    """Coefficients ``a_e = exp(phi(i) - c_e - phi(t))`` of a renumbered graph for new costs."""
    for i in prange(1, indptr.size - 1):
        pi_ = phi[i]
        for j in range(indptr[i], indptr[i + 1]):
            coef[j] = np.exp(pi_ - costs[edges[j]] - phi[heads[j]])


@njit(cache=True, fastmath={"reassoc", "contract"})
def sor_sweep(indptr, cols, coef, rhs, x, omega, backwards, relative):
    """One SOR sweep of ``x(i) = rhs(i) + sum_j coef_j x(cols_j)`` over the rows, in place.

    Rows are visited in increasing order, or decreasing when ``backwards``. Returns the largest change,
    relative to the larger of the old and new value when ``relative`` (for ``y = exp(J - V)`` that is
    the change of V to first order).

    Speed (the sweep is the engine's inner loop; rows are short, about 20 entries): indices are
    unsigned, so the compiler drops the negative-index wrap-around and can vectorise the row's
    gather; the row sum may be reassociated (``fastmath`` reassoc/contract only: no assumptions about
    inf or NaN), which changes it by rounding only; the relative change is compared by a product,
    and divided only when it is a new maximum.
    """
    n = indptr.size - 1
    delta = 0.0
    one = np.uint64(1)
    for step in range(n):
        i = np.uint64(n - 1 - step if backwards else step)
        acc = 0.0
        for j in range(np.uint64(indptr[i]), np.uint64(indptr[i + one])):
            acc += coef[j] * x[np.uint64(cols[j])]
        acc += rhs[i]
        old = x[i]
        new = old + omega * (acc - old)
        if new < 0.0:  # over-relaxation overshot below zero: take the plain Gauss-Seidel value
            new = acc
        x[i] = new
        d = abs(new - old)
        if relative:
            m = max(new, old)  # the change of log x to first order, and never above 1
            if d > delta * m:
                delta = d / m
        elif d > delta:
            delta = d
    return delta


@njit(cache=True)
def transpose_csr(indptr, cols, n_cols, t_indptr, t_cols, t_perm):
    """CSR of the transpose by a counting sort on the columns (``t_indptr`` must be zero on entry).

    ``t_perm[k]`` is the position in the original arrays of the transpose's k-th entry, so the
    transposed values of any ``values`` array are ``values[t_perm]``.
    """
    n = indptr.size - 1
    for j in range(cols.size):
        t_indptr[cols[j] + 1] += 1
    for c in range(n_cols):
        t_indptr[c + 1] += t_indptr[c]
    fill = t_indptr[:-1].copy()
    for i in range(n):
        for j in range(indptr[i], indptr[i + 1]):
            c = cols[j]
            pos = fill[c]
            t_cols[pos] = i
            t_perm[pos] = j
            fill[c] = pos + 1


@threaded
def ordered_policy(indptr, heads, coef, y, pi):
    """``pi_e = a_e y(t) / sum_{e' in row} a_e' y(t')``: the soft policy on the renumbered graph."""
    for i in prange(1, indptr.size - 1):
        acc = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            p = coef[e] * y[heads[e]]
            pi[e] = p
            acc += p
        for e in range(indptr[i], indptr[i + 1]):
            pi[e] /= acc


@threaded
def scatter_visits(indptr, new_edges, pi, occupancy, out):
    """``out[original edge] = occupancy(tail) * pi_e`` for every edge of the renumbered graph."""
    for i in prange(1, indptr.size - 1):
        d = occupancy[i]
        for e in range(indptr[i], indptr[i + 1]):
            out[new_edges[e]] = d * pi[e]


# ------------------------------------------------------------------ divergence bounds (Collatz-Wielandt)
@njit(cache=True)
def growth_rounds(indptr, heads, costs, goal, log_x, rounds, keep):
    """Prune ``S`` to the nodes whose ratio ``(M_SS x)_s / x_s`` is at least one, round by round.

    ``S`` starts as the nodes with finite ``log_x`` (goal excluded); ``keep`` (N,) bool receives it.
    Every round drops, all at once, the nodes of ``S`` whose ratio over the edges inside ``S`` is
    below one. Ratio terms are ``exp(min(-c_e + log x_t - log x_s, 700))``, summed in edge order.
    Returns ``(first, theta, size)``: ``first`` the largest ratio of the first round (with
    ``log_x = 0`` on a set, its largest out-weight row sum); ``theta`` the smallest ratio of the
    surviving ``S`` and ``size`` its size, or ``(first, 0.0, 0)`` when ``S`` empties or does not
    settle within ``rounds``.
    """
    n = indptr.size - 1
    members = np.empty(n, dtype=np.int64)
    m = 0
    for s in range(n):
        ok = s != goal and np.isfinite(log_x[s])
        keep[s] = ok
        if ok:
            members[m] = s
            m += 1
    ratio = np.empty(n)
    first = 0.0
    for r in range(rounds):
        n_low = 0
        theta = np.inf
        for i in range(m):
            s = members[i]
            ls = log_x[s]
            acc = 0.0
            for e in range(indptr[s], indptr[s + 1]):
                t = heads[e]
                if keep[t]:
                    acc += np.exp(min(-costs[e] + log_x[t] - ls, 700.0))
            ratio[s] = acc
            if acc < 1.0:
                n_low += 1
            if acc < theta:
                theta = acc
            if r == 0 and acc > first:
                first = acc
        if n_low == 0:
            if m == 0:
                return first, 0.0, 0
            return first, theta, m
        kept = 0
        for i in range(m):  # drop the low nodes all at once (their ratios were read above)
            s = members[i]
            if ratio[s] < 1.0:
                keep[s] = False
            else:
                members[kept] = s
                kept += 1
        m = kept
        if m == 0:
            return first, 0.0, 0
    return first, 0.0, 0


_MOVED = {
    "hioc.planning.horizon_kernels": (
        "KEEP_Z_BYTES", "PADDED_MAX_FILL", "PADDED_MIN_STEPS", "csr_linear_steps",
        "linear_ratio_steps", "linear_steps", "linear_visit_steps", "padded_linear_steps",
        "padded_ratio_steps", "padded_rows", "unpad_rows", "values_from_z",
    ),
    "hioc.planning.fastmath": ("PREFETCH_ROWS", "prefetch", "prefetch_span"),
}  # fmt: skip


def __getattr__(name):
    """The finite horizon's linear-form kernels and the prefetch helpers live in their own modules
    (:mod:`hioc.planning.horizon_kernels`, :mod:`hioc.planning.fastmath`); ``kernels.NAME`` still
    finds them (imported on first use: horizon_kernels itself imports this module)."""
    import importlib

    for module, names in _MOVED.items():
        if name in names:
            return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
