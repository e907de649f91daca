"""Symmetric k-nearest-neighbour graphs in CSR form, the edges of Algorithm 1's roadmaps (paper 002).

Every point is joined to its ``k`` nearest other points (Euclidean distance, a KD-tree on all cores)
and the union of those edges and their reverses is stored as a directed graph without parallel edges.

The search is exact by default. ``eps > 0`` asks the KD-tree for an approximate search with a
guarantee (scipy's ``cKDTree.query(..., eps=)``): the ``j``-th neighbour returned is no farther
than ``(1 + eps)`` times the true ``j``-th nearest distance, for every ``j``. On a 210,000-node
7-D roadmap of paper 002, ``eps = 0.5`` costs 0.38 times the exact search's CPU and keeps 97.7 %
of the exact neighbours, the mean edge 0.14 % longer (docs/benchmarks.md, "Approximate k-NN").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from hioc._progress import progress_bar
from hioc._validation import as_float_array, as_int_array, check_param, check_points
from hioc.errors import InvalidParameterError

__all__ = ["knn_csr", "knn_query", "symmetric_csr"]


def knn_csr(
    points: np.ndarray, k: int, *, eps: float = 0.0, progress: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Symmetrised k-nearest-neighbour graph of ``points`` (N, D) in CSR form.

    Node ``u`` gets an edge to each of its ``k`` nearest other points and from each of them, once:
    the undirected k-NN graph stored as directed edges both ways, without parallel edges.
    ``eps`` is :func:`knn_query`'s (0: exact).

    Returns
    -------
    indptr : array of int64, shape (N + 1,)
    heads : array of int32, shape (E,)
        Sorted increasingly within each row.
    lengths : array of float64, shape (E,)
        Euclidean length of every edge.
    """
    nbr, dist = knn_query(points, k, eps=eps, progress=progress)
    return symmetric_csr(nbr, dist)


def knn_query(
    points: np.ndarray, k: int, *, eps: float = 0.0, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest other points of every point, by a KD-tree on all cores.

    Parameters
    ----------
    points : array of float, shape (N, D)
    k : int
        In ``1 .. N - 1``.
    eps : float
        0 for the exact neighbours; ``eps > 0`` for an approximate search in which the ``j``-th
        neighbour returned is at most ``(1 + eps)`` times as far as the true ``j``-th nearest
        point (fewer tree nodes visited: see the module docstring for what it saves).
    progress : bool
        Show a progress bar over the queries (on a terminal only, never in CI).

    Returns
    -------
    nbr : array of int, shape (N, k)
        Neighbour ids, nearest first; a point is never its own neighbour.
    dist : array of float, shape (N, k)
        Their Euclidean distances.
    """
    points = check_points(points, "points", ("N", "D"), min_rows=2)
    n = points.shape[0]
    try:
        k = check_param("knn_query", "k", k, int, 1, n - 1, closed="both")
    except InvalidParameterError as exc:
        raise InvalidParameterError(
            f"{exc} A point's neighbours are the other points: points has N = {n} rows."
        ) from None
    eps = float(check_param("knn_query", "eps", eps, float, 0, None, closed="left"))
    # Squared distances must not overflow: beyond that the tree reports no neighbour (id N, inf).
    extent = float(np.max(np.ptp(points, axis=0))) if n else 0.0
    if not extent * math.sqrt(points.shape[1]) < _MAX_EXTENT:
        raise InvalidParameterError(
            f"points spread over {extent:.3g} along one axis: their distances overflow float64 "
            f"(the k-NN search needs spreads below {_MAX_EXTENT:.0e} / sqrt(D)). Rescale the "
            "points (for example to metres or radians)."
        )
    # leafsize 32 and a sliding-midpoint tree measured fastest for 7-D roadmaps (hioc bench roadmap).
    tree = cKDTree(points, leafsize=32, balanced_tree=False)
    # Query in the tree's own leaf order: consecutive queries then walk the same leaves (cache).
    order = tree.indices
    dist = np.empty((n, k + 1))
    nbr = np.empty((n, k + 1), dtype=np.intp)
    block = 1 << 16  # queries per call: large enough for every core, small enough for a bar
    with progress_bar(total=n, desc="k-NN search", enabled=progress and n > block) as bar:
        for lo in range(0, n, block):
            hi = min(lo + block, n)
            dist[lo:hi], nbr[lo:hi] = tree.query(points[order[lo:hi]], k=k + 1, eps=eps, workers=-1)
            bar.update(hi - lo)
    inv = np.empty(n, dtype=np.int64)
    inv[order] = np.arange(n)
    dist, nbr = dist[inv], nbr[inv]
    # Drop each point from its own list: column 0, unless exact duplicates tie with it.
    rows = np.arange(n)
    is_self = nbr == rows[:, None]
    drop = np.where(is_self.any(axis=1), is_self.argmax(axis=1), k)
    keep = np.ones_like(is_self)
    keep[rows, drop] = False
    return nbr[keep].reshape(n, k), dist[keep].reshape(n, k)


_MAX_EXTENT = 1e150
"""Largest spread of the points along an axis for which squared distances stay finite (times sqrt D)."""


def _check_neighbours(nbr: Any, dist: Any) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (N, k) of ids in [0, N), no self loops, no repeats within a row, and their
    finite, non-negative lengths (N, k).

    Out-of-range ids would make scipy build an invalid CSR matrix and corrupt memory; a repeated
    neighbour would become a parallel edge; NaN or negative lengths are no lengths.
    """
    nb = as_int_array(nbr, "nbr", "(N, k)")
    if nb.ndim != 2:
        raise InvalidParameterError(
            f"nbr must be an int array (N, k) of neighbour ids; got shape {nb.shape} and dtype "
            f"{nb.dtype}."
        )
    n = nb.shape[0]
    d = as_float_array(dist, "dist", "(N, k), the shape of nbr")
    if d.shape != nb.shape:
        raise InvalidParameterError(f"dist must have the shape of nbr, {nb.shape}; got {d.shape}.")
    bad = np.flatnonzero(~(d >= 0) | ~np.isfinite(d))  # NaN fails both comparisons
    if bad.size:
        r, c = divmod(int(bad[0]), nb.shape[1])
        raise InvalidParameterError(
            f"dist must hold finite, non-negative lengths; dist[{r}, {c}] = {float(d[r, c])}."
        )
    if nb.size:
        lo, hi = int(nb.min()), int(nb.max())
        if lo < 0 or hi >= n:
            raise InvalidParameterError(
                f"nbr must hold node ids in [0, {n - 1}]; got {hi if hi >= n else lo}. Ask "
                "knn_query for fewer neighbours than points."
            )
        loops = np.flatnonzero(np.any(nb == np.arange(n)[:, None], axis=1))
        if loops.size:
            raise InvalidParameterError(
                f"nbr must not hold self loops; node {int(loops[0])} lists itself as a neighbour."
            )
        ordered = np.sort(nb, axis=1)
        repeats = np.flatnonzero(np.any(ordered[:, 1:] == ordered[:, :-1], axis=1))
        if repeats.size:
            u = int(repeats[0])
            v = int(ordered[u, 1:][ordered[u, 1:] == ordered[u, :-1]][0])
            raise InvalidParameterError(
                f"nbr must not repeat a neighbour within a row; node {u} lists node {v} twice. "
                "Give every node distinct neighbours (as knn_query does)."
            )
    return nb, d


def symmetric_csr(nbr: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR arrays of the union of the edges ``u -> nbr[u, i]`` and their reverses.

    Parameters
    ----------
    nbr : array of int, shape (N, k)
        Out-neighbours of every node (no self loops, no repeats within a row).
    dist : array of float, shape (N, k)
        Length of every such edge (equal both ways).

    Returns
    -------
    indptr (N + 1,), heads (E,) sorted within rows, lengths (E,), as in :func:`knn_csr`.
    """
    nbr, dist = _check_neighbours(nbr, dist)
    n, k = nbr.shape
    # Rows sorted by head make a canonical CSR matrix A; A.T by scipy's counting-sort transpose,
    # and the elementwise maximum of the two merges their sorted rows in linear time. The stored
    # value is 1 + the flat k-NN slot of the edge (never 0, so no entry is pruned), from which the
    # length is read back exactly; a mutual pair keeps one of its two equal-length slots.
    by_head = np.argsort(nbr, axis=1, kind="stable")
    heads = np.take_along_axis(nbr, by_head, axis=1).ravel().astype(np.int32)
    slots = (by_head + (np.arange(n, dtype=np.int64) * k)[:, None]).ravel() + 1
    a = csr_matrix((slots, heads, np.arange(0, n * k + 1, k, dtype=np.int64)), shape=(n, n))
    a.has_sorted_indices = True
    both = a.maximum(a.T.tocsr())
    lengths = dist.ravel()[both.data - 1]
    return both.indptr.astype(np.int64), both.indices.astype(np.int32), lengths
