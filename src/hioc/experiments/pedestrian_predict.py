"""Prediction measures for the pedestrian experiment: sampled walks against held-out walkers.

* :func:`continue_walks`: sample continuations of a partial cell path step by step from a fitted
  :class:`hioc.GibbsIOC` (with value features the policy reads the history, so every step is drawn
  with the walk so far as the history, as in the likelihood).
* :func:`modified_hausdorff`: the modified Hausdorff distance of Dubuisson and Jain (1994),
  ``max(mean_a min_b |a - b|, mean_b min_a |a - b|)``.
* :func:`position_along`: where a walker at speed ``v`` is after ``t`` seconds along a polyline.
* :func:`turning_angles`: the unsigned angles between successive displacements of a path.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

import hioc
from hioc.decision_set import segment_log_partition
from hioc.decisions import DecisionArrays, concat_ranges
from hioc.errors import InvalidParameterError
from hioc.planning import check_costs, partial_cost_to_go

__all__ = [
    "ANGLE_BINS",
    "angle_histogram",
    "continue_walks",
    "modified_hausdorff",
    "position_along",
    "turning_angles",
]

#: Turning angles on an 8-connected grid are multiples of 45 degrees: one bin each.
ANGLE_BINS = np.deg2rad([0.0, 45.0, 90.0, 135.0, 180.0])


def continue_walks(
    model: hioc.GibbsIOC,
    graph: hioc.Graph,
    goal: int,
    prefix: Any,
    n: int,
    n_steps: int,
    rng: np.random.Generator,
) -> list[np.ndarray]:
    """``n`` continuations of the node path ``prefix`` by at most ``n_steps`` steps each.

    At every step the candidates are the current node's out-edges whose head can reach ``goal``
    (those of the likelihood), and the next one is drawn from the fitted ``p(a | o)`` with the walk
    so far as the history. A walk that reaches ``goal`` stops there.

    The policy is that of ``model.predict_proba`` on the walks' decisions, with its arithmetic:
    ``E = w_v . f_v + C + J`` with ``J`` from one bounded-Dijkstra search to ``goal``
    (:func:`hioc.planning.partial_cost_to_go`, as :meth:`hioc.DecisionSet.evaluate` runs it),
    computed once for all the steps instead of once a step.

    Returns
    -------
    list of array of int
        Each starts with ``prefix``.
    """
    prefix = np.asarray(prefix, dtype=np.int64)
    if prefix.ndim != 1 or prefix.size < 1:
        raise InvalidParameterError(f"prefix must be a non-empty node path; got {prefix!r}.")
    costs = check_costs(graph, graph.edge_costs(model.cost_weights_))
    j = partial_cost_to_go(
        graph, None, goal, prefix, adjacency=graph.reverse_adjacency(costs)
    ).values
    finite = np.isfinite(j)
    vf, wv = model.value_features, model.value_weights_
    walks = [list(prefix.tolist()) for _ in range(n)]
    active = [i for i in range(n) if walks[i][-1] != goal]
    for _ in range(n_steps):
        if not active:
            break
        nodes = np.array([walks[i][-1] for i in active], dtype=np.int64)
        lo, hi = graph.indptr[nodes], graph.indptr[nodes + 1]
        out = concat_ranges(lo, hi)
        owner = np.repeat(np.arange(nodes.size), hi - lo)
        keep = finite[graph.heads[out]]
        out, owner = out[keep], owner[keep]
        offsets = np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=nodes.size))])
        value = 0.0
        if vf is not None and wv.size:
            arrays = DecisionArrays.from_walks(
                graph, goal, [walks[i] for i in active], offsets, out
            )
            value = np.asarray(vf.transform(arrays), dtype=np.float64) @ wv
        energies = value + costs[out] + j[graph.heads[out]]
        _, probs = segment_log_partition(energies, offsets)
        still = []
        for k, i in enumerate(active):
            p = probs[offsets[k] : offsets[k + 1]]
            a = int(rng.choice(p.size, p=p / p.sum()))
            nxt = int(graph.heads[out[offsets[k] + a]])
            walks[i].append(nxt)
            if nxt != goal:
                still.append(i)
        active = still
    return [np.asarray(w, dtype=np.int64) for w in walks]


def modified_hausdorff(a: Any, b: Any) -> float:
    """Modified Hausdorff distance between point sets ``a`` (m, 2) and ``b`` (k, 2)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or not len(a) or not len(b):
        raise InvalidParameterError("modified_hausdorff needs two non-empty (m, 2) point sets.")
    d_ab = cKDTree(b).query(a)[0].mean()
    d_ba = cKDTree(a).query(b)[0].mean()
    return float(max(d_ab, d_ba))


def position_along(points: Any, distance: float) -> np.ndarray:
    """The point at arc length ``distance`` along the polyline ``points`` (m, 2), clamped to its end."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 1:
        return p[0].copy()
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = float(np.clip(distance, 0.0, cum[-1]))
    return np.array([np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])])


def turning_angles(points: Any) -> np.ndarray:
    """Unsigned angles (rad, in [0, pi]) between successive displacements of a path (m, 2)."""
    d = np.diff(np.asarray(points, dtype=np.float64), axis=0)
    d = d[np.linalg.norm(d, axis=1) > 0]
    if len(d) < 2:
        return np.zeros(0)
    u, v = d[:-1], d[1:]
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return np.arctan2(np.abs(cross), np.sum(u * v, axis=1))  # exact near 0 and pi, unlike arccos


def angle_histogram(angles: Any) -> np.ndarray:
    """Fractions of turning angles nearest to 0, 45, 90, 135, 180 degrees, shape (5,)."""
    a = np.asarray(angles, dtype=np.float64)
    if a.size == 0:
        return np.zeros(ANGLE_BINS.size)
    idx = np.argmin(np.abs(a[:, None] - ANGLE_BINS[None, :]), axis=1)
    return np.bincount(idx, minlength=ANGLE_BINS.size) / a.size
