"""Node costs and feature counts straight from histogram bins (one active bin per feature group).

The arm scenes' node features are one-hot within each of G groups (paper 002's ~100 histogram
features: :class:`hioc.worlds.arm.features.ArmFeatures`), stored as the active bin of every group,
``bins`` (N, G) uint8, and the groups' first columns ``offsets`` (G + 1,). The column of group ``j``
at node ``i`` is ``offsets[j] + bins[i, j]``. The two kernels below read the uint8 bins directly
instead of first widening them to an (N, G) int64 column matrix: on a 210,000-node scene with 16
groups that matrix is 27 MB, and building it, gathering the weights through it and counting
through it took ~28 ms of a streamed scene's ~280 ms gradient (docs/benchmarks.md, issue 14).

Both give the numbers of the column-matrix route: :func:`binned_costs` adds a node's weights in
group order (as ``w[columns].sum(axis=1)`` does up to its pairwise rounding), and
:func:`binned_counts` accumulates in the order of ``np.bincount(columns.ravel(), weights)``, node
by node and group by group, so its sums are the same to the last bit.

The edge side of a node-cost model: an edge costs its head's node cost (:func:`head_costs`, the
gather ``node_cost[heads]`` with its minimum), and a node's expected visits are the sum of its
in-edges' (:func:`head_sums`, ``np.bincount(heads, weights)`` in the same order, so the same
sums). On a 4.2M-edge scene they take 5.6 and 6.3 ms against numpy's 14.9 (gather and min) and
12.6 ms (2026-12-22): 15 ms of a scene gradient's ~210.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["binned_costs", "binned_counts", "head_costs", "head_sums"]


@njit(cache=True)
def binned_costs(bins: np.ndarray, offsets: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_j w[offsets[j] + bins[i, j]]`` for every node ``i``: the node costs (N,)."""
    n, g = bins.shape
    out = np.empty(n)
    for i in range(n):
        s = 0.0
        for j in range(g):
            s += w[offsets[j] + bins[i, j]]
        out[i] = s
    return out


@njit(cache=True)
def binned_counts(
    bins: np.ndarray, offsets: np.ndarray, weights: np.ndarray, n_features: int
) -> np.ndarray:
    """Feature totals (D,): every node's ``weights[i]`` added to each of its G active columns."""
    n, g = bins.shape
    out = np.zeros(n_features)
    for i in range(n):
        wi = weights[i]
        for j in range(g):
            out[offsets[j] + bins[i, j]] += wi
    return out


@njit(cache=True, nogil=True)
def head_costs(node_cost: np.ndarray, heads: np.ndarray) -> tuple[np.ndarray, float]:
    """``node_cost[heads]`` (E,) and its smallest entry (``inf`` for no edge), in one pass."""
    out = np.empty(heads.shape[0])
    low = np.inf
    for e in range(heads.shape[0]):
        x = node_cost[heads[e]]
        out[e] = x
        if x < low:
            low = x
    return out, low


@njit(cache=True, nogil=True)
def head_sums(heads: np.ndarray, values: np.ndarray, n_nodes: int) -> np.ndarray:
    """``np.bincount(heads, weights=values, minlength=n_nodes)``: per node, its in-edges' sum."""
    out = np.zeros(n_nodes)
    for e in range(heads.shape[0]):
        out[heads[e]] += values[e]
    return out
