"""Projection of a continuous demonstration onto a graph: the modified Dijkstra of paper 002 (Eq. 3).

Paper 002 (Byravan et al., "Graph-based inverse optimal control for robot manipulation", Sec. 3.1)
learns costs on a joint-space roadmap (:mod:`hioc.roadmap`); a demonstrated trajectory
``xi_1 .. xi_T`` becomes a node path of that graph by a Dijkstra search whose step cost depends on
the progress made along the demonstration, see :func:`project_demonstration`.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from hioc._validation import as_float_array, as_int_array, check_param, check_points
from hioc.data import Demonstration
from hioc.errors import InvalidDemonstrationError, InvalidParameterError, NoPathError
from hioc.graph import Graph
from hioc.planning import check_node

if TYPE_CHECKING:
    from hioc.roadmap import Roadmap

__all__ = ["DEFAULT_GAMMA", "project_demonstration", "projection_objective"]

DEFAULT_GAMMA = 1.0
"""gamma, the weight of the transition length in the projection (Eq. 3 of 002; not in the paper)."""


def project_demonstration(
    graph: Graph | Roadmap,
    trajectory: Any,
    *,
    gamma: float = DEFAULT_GAMMA,
    start: int | None = None,
    goal: int | None = None,
) -> Demonstration:
    """Project a continuous demonstration onto the graph (the modified Dijkstra of 002, Eq. 3).

    Paper 002 grows a path from the start vertex ``V_s``: from a parent vertex ``V_p`` it steps to
    the neighbour

        V_n = argmin_{V_j in E(V_p)}  gamma ||V_j - V_p|| + min_{k = p .. T} ||V_j - xi_k||   (3)

    where ``xi_p`` is the point of the demonstration closest to the parent within the part not yet
    passed (``xi_1`` at the start vertex): the first term is the transition length, the second the
    distance to the *remaining* demonstration. Summed over the steps this is the objective
    (see :func:`projection_objective`)

        C(V_0 .. V_n) = sum_t  gamma ||V_t - V_{t-1}|| + ||V_t - xi_{p_t}||,
        p_t = argmin_{k >= p_{t-1}} ||V_t - xi_k||,   p_0 = 1,

    and Dijkstra's algorithm finds the path from ``V_s`` to ``V_g`` that minimises it. The step cost
    depends on the progress ``p`` along the demonstration, not on the vertex alone, so the search
    runs over states (vertex, progress). It stays exact while it settles, per vertex, only states of
    strictly smaller progress than those already settled: a state with less progress and no more
    cost reaches every continuation at no more cost (its minimum in Eq. 3 is over a longer suffix,
    and its next progress is never larger). Settled paths never revisit a vertex, and the search
    stops when it settles the goal.

    Parameters
    ----------
    graph : Graph or Roadmap
        A graph with node positions (N, D) (a Roadmap's start and goal nodes are the defaults).
    trajectory : array of float, shape (T, D)
        The demonstration ``xi_1 .. xi_T``, in the same space as the positions.
    gamma : float
        Weight of the transition length (>= 0); larger gives shorter, straighter paths.
    start, goal : int, optional
        Start and goal vertices. Default: the Roadmap's; for a plain Graph, the nodes nearest to the
        first and the last point of the demonstration.

    Returns
    -------
    Demonstration
        The projected path on ``graph`` (the Roadmap's graph), from ``start`` to ``goal``.

    Raises
    ------
    InvalidDemonstrationError
        The trajectory is not a finite (T, D) array with T >= 2 and the graph's D.
    NoPathError
        The goal cannot be reached from the start: sample the roadmap with a larger k or n_nodes.
    """
    from hioc.roadmap import Roadmap  # the roadmap module builds on this one

    owner = "project_demonstration"
    roadmap = graph if isinstance(graph, Roadmap) else None
    if roadmap is not None:
        graph = roadmap.graph
    if not isinstance(graph, Graph):
        raise InvalidParameterError(
            f"The 'graph' parameter of {owner} must be a hioc.Graph or a Roadmap. Got "
            f"{type(graph).__name__} instead."
        )
    if graph.positions is None:
        raise InvalidParameterError(
            f"{owner} needs node positions (N, D) to measure distances; build the graph with "
            "positions=..., as sample_roadmap does."
        )
    gamma = float(check_param(owner, "gamma", gamma, float, 0, None, closed="left"))
    traj = _check_trajectory(trajectory, graph.positions.shape[1])
    pos = graph.positions
    if start is None:
        start = roadmap.start_node if roadmap is not None else _nearest(pos, traj[0])
    if goal is None:
        goal = roadmap.goal_node if roadmap is not None else _nearest(pos, traj[-1])
    start, goal = check_node(graph, start, "start"), check_node(graph, goal, "goal")
    if start == goal:
        raise InvalidParameterError(
            f"start and goal are the same node ({start}); a projected path needs two distinct "
            "end nodes. Pass other start/goal nodes."
        )
    nodes = _projection_search(graph.indptr, graph.heads, pos, traj, gamma, start, goal)
    if nodes.size == 0:
        raise NoPathError(
            f"the goal node {goal} cannot be reached from the start node {start}: the graph is too "
            "sparse to connect them. Sample the roadmap with a larger k or n_nodes."
        )
    return Demonstration(graph, nodes)


def projection_objective(
    positions: Any, nodes: Any, trajectory: Any, gamma: float = DEFAULT_GAMMA
) -> float:
    """The objective that :func:`project_demonstration` minimises (Eq. 3 of 002, summed).

    ``sum_t gamma ||q_t - q_{t-1}|| + min_{k >= p_{t-1}} ||q_t - xi_k||`` over the steps of the path
    ``q_0 .. q_n``, with the progress ``p_t`` the (first) minimiser, ``p_0 = 0``.

    Parameters
    ----------
    positions : array of float, shape (N, D)
    nodes : array of int, shape (n + 1,)
        A node path.
    trajectory : array of float, shape (T, D)
    gamma : float
    """
    pos = check_points(positions, "positions", ("N", "D"), min_rows=1)
    gamma = float(
        check_param("projection_objective", "gamma", gamma, float, 0, None, closed="left")
    )
    ids = as_int_array(nodes, "nodes", "(n + 1,), a path of node ids")
    if ids.ndim != 1:
        raise InvalidParameterError(
            f"nodes must be a 1-D int array of node ids (a path); got shape {ids.shape} and dtype "
            f"{ids.dtype}."
        )
    if ids.size and (ids.min() < 0 or ids.max() >= pos.shape[0]):
        bad = int(ids.max()) if ids.max() >= pos.shape[0] else int(ids.min())
        raise InvalidParameterError(
            f"nodes must be node ids in [0, {pos.shape[0] - 1}] (rows of positions); got {bad}."
        )
    nodes = ids.astype(np.int64)
    traj = _check_trajectory(trajectory, pos.shape[1])
    total, progress = 0.0, 0
    for prev, node in itertools.pairwise(nodes):
        dist = np.linalg.norm(traj[progress:] - pos[node], axis=1)
        step = int(np.argmin(dist))
        total += gamma * float(np.linalg.norm(pos[node] - pos[prev])) + float(dist[step])
        progress += step
    if not math.isfinite(total):
        raise InvalidParameterError(
            f"the projection objective overflows ({total}): positions or trajectory hold values so "
            "large that their distances are not finite floats. Rescale them."
        )
    return total


def _check_trajectory(trajectory: Any, n_dims: int) -> np.ndarray:
    traj = as_float_array(trajectory, "trajectory", f"(T, {n_dims})", InvalidDemonstrationError)
    if traj.ndim != 2 or traj.shape[1] != n_dims or traj.shape[0] < 2:
        raise InvalidDemonstrationError(
            f"trajectory (a continuous demonstration) must have shape (T, {n_dims}) with T >= 2 points of the "
            f"graph's {n_dims} dimensions; got shape {traj.shape}. Pass one configuration per row."
        )
    bad = np.flatnonzero(~np.all(np.isfinite(traj), axis=1))
    if bad.size:
        raise InvalidDemonstrationError(
            f"trajectory (the demonstration) has non-finite values (NaN or inf) at point {int(bad[0])} (and "
            f"{bad.size - 1} more points); interpolate or drop those points first."
        )
    return np.ascontiguousarray(traj)


def _nearest(positions: np.ndarray, point: np.ndarray) -> int:
    return int(np.argmin(np.einsum("ij,ij->i", positions - point, positions - point)))


@numba.njit(cache=True, nogil=True)
def _projection_search(
    indptr: np.ndarray,
    heads: np.ndarray,
    pos: np.ndarray,
    traj: np.ndarray,
    gamma: float,
    start: int,
    goal: int,
) -> np.ndarray:
    """Dijkstra over (vertex, progress) states with dominance pruning; returns the node path.

    An empty array means the goal was not reached. The heap is binary, over parallel arrays.
    """
    n, d = pos.shape
    t_len = traj.shape[0]
    # best[v]: smallest progress of a settled state of v (t_len: none yet). A popped state (v, p)
    # is dominated, and skipped, when best[v] <= p.
    best = np.full(n, t_len, dtype=np.int64)
    # The last label pushed for every vertex, (progress, cost): a new label with no less progress
    # and no less cost is dominated by it (that label, or one dominating it, will be settled first).
    pushed_prog = np.full(n, t_len, dtype=np.int64)
    pushed_cost = np.full(n, np.inf)
    cap = 1024
    h_cost = np.empty(cap)
    h_node = np.empty(cap, dtype=np.int64)
    h_prog = np.empty(cap, dtype=np.int64)
    h_par = np.empty(cap, dtype=np.int64)
    s_node = np.empty(cap, dtype=np.int64)
    s_par = np.empty(cap, dtype=np.int64)
    size = 0
    n_settled = 0
    # The start state: progress 0 (xi_s), no parent.
    h_cost[0], h_node[0], h_prog[0], h_par[0] = 0.0, start, 0, -1
    size = 1
    while size > 0:
        cost, v, p, par = h_cost[0], h_node[0], h_prog[0], h_par[0]
        # Pop: move the last entry to the root and sift it down.
        size -= 1
        if size > 0:
            lc, ln, lp, lq = h_cost[size], h_node[size], h_prog[size], h_par[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and h_cost[c + 1] < h_cost[c]:
                    c += 1
                if h_cost[c] >= lc:
                    break
                h_cost[i], h_node[i], h_prog[i], h_par[i] = (
                    h_cost[c],
                    h_node[c],
                    h_prog[c],
                    h_par[c],
                )
                i = c
            h_cost[i], h_node[i], h_prog[i], h_par[i] = lc, ln, lp, lq
        if best[v] <= p:
            continue
        best[v] = p
        if n_settled == s_node.size:
            s_node = np.concatenate((s_node, np.empty(s_node.size, dtype=np.int64)))
            s_par = np.concatenate((s_par, np.empty(s_par.size, dtype=np.int64)))
        me = n_settled
        s_node[me], s_par[me] = v, par
        n_settled += 1
        if v == goal:
            length = 0
            i = me
            while i >= 0:
                length += 1
                i = s_par[i]
            path = np.empty(length, dtype=np.int64)
            i = me
            for j in range(length - 1, -1, -1):
                path[j] = s_node[i]
                i = s_par[i]
            return path
        for e in range(indptr[v], indptr[v + 1]):
            u = heads[e]
            if best[u] <= p:  # its next progress is >= p: dominated already
                continue
            step = 0.0
            for j in range(d):
                diff = pos[u, j] - pos[v, j]
                step += diff * diff
            # The closest point of the remaining demonstration xi_p .. xi_T (Eq. 3, 2nd term).
            near = np.inf
            q = p
            for k in range(p, t_len):
                dist2 = 0.0
                for j in range(d):
                    diff = pos[u, j] - traj[k, j]
                    dist2 += diff * diff
                if dist2 < near:
                    near = dist2
                    q = k
            if best[u] <= q:
                continue
            new_cost = cost + gamma * np.sqrt(step) + np.sqrt(near)
            if pushed_prog[u] <= q and pushed_cost[u] <= new_cost:
                continue
            pushed_prog[u], pushed_cost[u] = q, new_cost
            # Push and sift up.
            if size == h_cost.size:
                h_cost = np.concatenate((h_cost, np.empty(size)))
                h_node = np.concatenate((h_node, np.empty(size, dtype=np.int64)))
                h_prog = np.concatenate((h_prog, np.empty(size, dtype=np.int64)))
                h_par = np.concatenate((h_par, np.empty(size, dtype=np.int64)))
            i = size
            size += 1
            while i > 0:
                up = (i - 1) // 2
                if h_cost[up] <= new_cost:
                    break
                h_cost[i], h_node[i], h_prog[i], h_par[i] = (
                    h_cost[up],
                    h_node[up],
                    h_prog[up],
                    h_par[up],
                )
                i = up
            h_cost[i], h_node[i], h_prog[i], h_par[i] = new_cost, u, q, me
    return np.empty(0, dtype=np.int64)
