"""Joint-space roadmaps (Algorithm 1 of paper 002) and the projection of demonstrations (Eq. 3).

Paper 002 (Byravan et al., "Graph-based inverse optimal control for robot manipulation", Sec. 3.1)
learns costs on a sparse graph in the robot's configuration space, built from the start and the goal
configuration alone, never from the demonstrations, so that the same recipe works in a new scene:

1. the straight line from the start ``xi_s`` to the goal ``xi_g`` is cut into ``m`` waypoints
   ``w_i = xi_s + i / (m - 1) (xi_g - xi_s)``, ``i = 0 .. m - 1``;
2. a diagonal covariance ``Sigma`` follows each joint's range of motion
   ``r_j = upper_j - lower_j``, capped at ``2 pi``, scaled so that the widest joint has unit
   variance: ``Sigma_jj = r_j / max r``;
3. a 1-D Gaussian kernel of variance ``sigma`` around the middle waypoint,
   ``s_i = exp(-(i - (m - 1) / 2)^2 / (2 sigma))``, widens the Gaussians towards the middle,
   ``Sigma_i = s_i Sigma``, and gives them proportionally more samples, ``M_i ~ s_i``;
4. ``M`` nodes in all (the start, the goal, and ``M - 2`` samples from the ``m`` Gaussians, each
   kept only inside the joint limits: samples outside are rejected and drawn again, so that every
   Gaussian keeps its count);
5. every node is joined to its ``k`` nearest neighbours (Euclidean distance in joint space) by an
   undirected edge, stored as two directed edges.

The paper does not give ``sigma``; we default to ``((m - 1) / 4)^2`` (25 for ``m = 21``): the
kernel's standard deviation is a quarter of the line, so the end Gaussians get ``exp(-2) = 0.14`` of
the middle one's variance and samples.

A continuous demonstration ``xi_1 .. xi_T`` is then projected onto the graph by a modified Dijkstra
search (Eq. 3), see :func:`project_demonstration`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order
from scipy.spatial import cKDTree

from hioc._validation import check_param
from hioc.errors import InvalidParameterError, NoPathError
from hioc.graph import Graph

__all__ = [
    "DEFAULT_K",
    "DEFAULT_N_NODES",
    "DEFAULT_N_WAYPOINTS",
    "MAX_JOINT_RANGE",
    "Roadmap",
    "default_sigma",
    "edge_lengths",
    "joint_variances",
    "sample_roadmap",
    "waypoint_counts",
    "waypoint_scales",
]

DEFAULT_N_NODES = 210_000
"""M, the number of nodes of the paper's graphs (002, Sec. 4.2)."""
DEFAULT_K = 15
"""k, the number of nearest neighbours each node is joined to (002, Sec. 4.2)."""
DEFAULT_N_WAYPOINTS = 21
"""m, the number of waypoints on the straight line from start to goal (002, Sec. 4.2)."""
MAX_JOINT_RANGE = 2.0 * math.pi
"""The cap on a joint's range of motion when the covariance is built (002, Sec. 3.1)."""

_OWNER = "sample_roadmap"


@dataclass(frozen=True, eq=False)
class Roadmap:
    """A sampled joint-space graph between a start and a goal configuration (Algorithm 1 of 002).

    Attributes
    ----------
    graph : Graph
        The roadmap: ``graph.positions`` (M, D) are the configurations, the edges both directions of
        every k-nearest-neighbour pair. Its node features are a placeholder column of ones, shape
        (M, 1); attach real ones with ``graph.with_features(node_features=...)``.
    start_node, goal_node : int
        Nodes holding the start and the goal configuration.
    waypoints : array of float, shape (m, D)
        The straight-line waypoints the Gaussians are centred on.
    waypoint_index : array of int, shape (M,)
        Which waypoint's Gaussian every node was drawn from (0 for the start, m - 1 for the goal).
    lower, upper : array of float, shape (D,)
        The joint limits every node lies within.
    variances : array of float, shape (D,)
        Diagonal of the base covariance ``Sigma`` (unit for the widest joint).
    scales : array of float, shape (m,)
        Kernel factor ``s_i`` of every waypoint: its Gaussian's covariance is ``s_i Sigma``.
    counts : array of int, shape (m,)
        Number of samples drawn from every waypoint's Gaussian (the start and goal not counted).
    k : int
        Number of nearest neighbours each node was joined to.
    sigma : float
        Variance of the kernel over waypoint indices.
    """

    graph: Graph
    start_node: int
    goal_node: int
    waypoints: np.ndarray
    waypoint_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    variances: np.ndarray
    scales: np.ndarray
    counts: np.ndarray
    k: int
    sigma: float
    _lengths: dict[str, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        n, d = self.n_nodes, self.n_dims
        m = self.waypoints.shape[0]
        checks = {
            "waypoints": (self.waypoints.shape, (m, d)),
            "waypoint_index": (self.waypoint_index.shape, (n,)),
            "lower": (self.lower.shape, (d,)),
            "upper": (self.upper.shape, (d,)),
            "variances": (self.variances.shape, (d,)),
            "scales": (self.scales.shape, (m,)),
            "counts": (self.counts.shape, (m,)),
        }
        for name, (got, want) in checks.items():
            if got != want:
                raise InvalidParameterError(f"Roadmap.{name} must have shape {want}; got {got}.")

    @property
    def n_nodes(self) -> int:
        """Number of nodes M."""
        return self.graph.n_nodes

    @property
    def n_dims(self) -> int:
        """Number of joints D."""
        return int(self.graph.positions.shape[1])

    @property
    def positions(self) -> np.ndarray:
        """The configurations of the nodes, shape (M, D)."""
        return self.graph.positions

    @property
    def start(self) -> np.ndarray:
        """The start configuration, shape (D,)."""
        return self.graph.positions[self.start_node]

    @property
    def goal(self) -> np.ndarray:
        """The goal configuration, shape (D,)."""
        return self.graph.positions[self.goal_node]

    @property
    def covariances(self) -> np.ndarray:
        """Covariance matrix of every waypoint's Gaussian, ``s_i diag(Sigma)``, shape (m, D, D)."""
        return self.scales[:, None, None] * np.diag(self.variances)[None]

    @property
    def edge_lengths(self) -> np.ndarray:
        """Joint-space length of every edge, ``||q_head - q_tail||``, shape (E,) (computed once)."""
        if "lengths" not in self._lengths:
            self._lengths["lengths"] = edge_lengths(self.graph)
        return self._lengths["lengths"]


# ---------------------------------------------------------------------- the recipe, step by step
def default_sigma(n_waypoints: int) -> float:
    """Our default kernel variance ``((m - 1) / 4)^2`` (the paper gives none): 25 for m = 21."""
    return ((n_waypoints - 1) / 4.0) ** 2


def joint_variances(lower: Any, upper: Any) -> np.ndarray:
    """Diagonal of the base covariance ``Sigma`` (002, Sec. 3.1), shape (D,).

    ``Sigma_jj = r_j / max_j r_j`` with ``r_j = min(upper_j - lower_j, 2 pi)``: proportional to the
    joint's range of motion, capped at 2 pi, and 1 for the widest joint.
    """
    ranges = np.minimum(np.asarray(upper, float) - np.asarray(lower, float), MAX_JOINT_RANGE)
    return ranges / ranges.max()


def waypoint_scales(n_waypoints: int, sigma: float) -> np.ndarray:
    """Kernel factors ``s_i = exp(-(i - (m - 1) / 2)^2 / (2 sigma))``, shape (m,); 1 mid-line."""
    i = np.arange(n_waypoints, dtype=np.float64)
    return np.exp(-((i - (n_waypoints - 1) / 2.0) ** 2) / (2.0 * sigma))


def waypoint_counts(n_samples: int, scales: np.ndarray) -> np.ndarray:
    """Split ``n_samples`` over the waypoints in proportion to ``scales`` (largest remainders).

    Returns an int array (m,) summing exactly to ``n_samples``.
    """
    share = n_samples * scales / scales.sum()
    counts = np.floor(share).astype(np.int64)
    short = n_samples - int(counts.sum())
    # The waypoints with the largest fractional parts get one more sample each (stable on ties).
    order = np.argsort(-(share - counts), kind="stable")
    counts[order[:short]] += 1
    return counts


def edge_lengths(graph: Graph, *, chunk: int = 1 << 20) -> np.ndarray:
    """Euclidean length of every edge between node positions, shape (E,).

    Parameters
    ----------
    graph : Graph
        A graph with ``positions`` (N, D).
    chunk : int
        Edges per vectorised block (bounds the temporary memory to ``chunk * D`` floats).
    """
    if graph.positions is None:
        raise InvalidParameterError(
            "edge_lengths needs node positions; build the graph with positions=(N, D)."
        )
    pos = graph.positions
    tails, heads = graph.tails, graph.heads
    out = np.empty(graph.n_edges)
    for lo in range(0, graph.n_edges, chunk):
        hi = min(lo + chunk, graph.n_edges)
        diff = pos[heads[lo:hi]] - pos[tails[lo:hi]]
        out[lo:hi] = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    return out


def _check_limits(start: Any, goal: Any, lower: Any, upper: Any) -> tuple[np.ndarray, ...]:
    arrays = {}
    for name, value in (("start", start), ("goal", goal), ("lower", lower), ("upper", upper)):
        a = np.asarray(value, dtype=np.float64)
        if a.ndim != 1 or a.size < 1:
            raise InvalidParameterError(
                f"{name} must be a 1-D array of joint values, shape (D,); got shape {a.shape}."
            )
        if not np.all(np.isfinite(a)):
            raise InvalidParameterError(f"{name} must be finite; got {a.tolist()}.")
        arrays[name] = a
    d = arrays["start"].size
    for name, a in arrays.items():
        if a.size != d:
            raise InvalidParameterError(
                f"start, goal, lower and upper must all have D = {d} joints (the size of start); "
                f"{name} has {a.size}."
            )
    lo, hi = arrays["lower"], arrays["upper"]
    bad = np.flatnonzero(hi <= lo)
    if bad.size:
        j = int(bad[0])
        raise InvalidParameterError(
            f"joint {j} has lower limit {lo[j]:.6g} >= upper limit {hi[j]:.6g}; every joint needs "
            "lower < upper."
        )
    for name in ("start", "goal"):
        q = arrays[name]
        out = np.flatnonzero((q < lo) | (q > hi))
        if out.size:
            j = int(out[0])
            raise InvalidParameterError(
                f"the {name} configuration is outside the joint limits: joint {j} is {q[j]:.6g}, "
                f"outside [{lo[j]:.6g}, {hi[j]:.6g}]. Clip it into the limits or widen the limits."
            )
    return arrays["start"], arrays["goal"], lo, hi


def _sample_inside(
    mean: np.ndarray,
    std: np.ndarray,
    count: int,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    *,
    max_rounds: int = 1000,
) -> np.ndarray:
    """``count`` draws of N(mean, diag(std^2)) restricted to the box [lower, upper] by rejection."""
    d = mean.size
    kept: list[np.ndarray] = []
    missing = count
    accept = 1.0
    for _ in range(max_rounds):
        if missing == 0:
            break
        n_draw = int(min(max(missing / max(accept, 1e-3) * 1.1, missing) + 16, 50 * count + 16))
        draws = mean + std * rng.standard_normal((n_draw, d))
        inside = np.all((draws >= lower) & (draws <= upper), axis=1)
        accept = max(float(inside.mean()), 1.0 / n_draw)
        good = draws[inside][:missing]
        kept.append(good)
        missing -= good.shape[0]
    if missing:
        raise InvalidParameterError(
            f"could not draw {count} samples inside the joint limits around waypoint "
            f"{mean.tolist()} ({missing} still missing after {max_rounds} rounds of rejection): "
            "the limits are far too tight for the Gaussian. Widen the joint limits or lower sigma."
        )
    return np.concatenate(kept, axis=0) if kept else np.empty((0, d))


def knn_csr(points: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Symmetrised k-nearest-neighbour graph of ``points`` (N, D) in CSR form.

    Node ``u`` gets an edge to each of its ``k`` nearest other points and from each of them, once:
    the undirected k-NN graph stored as directed edges both ways, without parallel edges.

    Returns
    -------
    indptr : array of int64, shape (N + 1,)
    heads : array of int32, shape (E,)
        Sorted increasingly within each row.
    lengths : array of float64, shape (E,)
        Euclidean length of every edge.
    """
    nbr, dist = knn_query(points, k)
    return symmetric_csr(nbr, dist)


def knn_query(points: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest other points of every point, by a KD-tree on all cores.

    Parameters
    ----------
    points : array of float, shape (N, D)
    k : int
        Fewer than N.

    Returns
    -------
    nbr : array of int, shape (N, k)
        Neighbour ids, nearest first; a point is never its own neighbour.
    dist : array of float, shape (N, k)
        Their Euclidean distances.
    """
    n = points.shape[0]
    # leafsize 32 and a sliding-midpoint tree measured fastest for 7-D roadmaps (bench_roadmap.py).
    tree = cKDTree(points, leafsize=32, balanced_tree=False)
    # Query in the tree's own leaf order: consecutive queries then walk the same leaves (cache).
    order = tree.indices
    dist, nbr = tree.query(points[order], k=k + 1, workers=-1)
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


def sample_roadmap(
    start: Any,
    goal: Any,
    lower: Any,
    upper: Any,
    *,
    n_nodes: int = DEFAULT_N_NODES,
    k: int = DEFAULT_K,
    n_waypoints: int = DEFAULT_N_WAYPOINTS,
    sigma: float | None = None,
    rng: np.random.Generator,
) -> Roadmap:
    """Sample a joint-space roadmap from a start to a goal configuration (Algorithm 1 of 002).

    Parameters
    ----------
    start, goal : array of float, shape (D,)
        Start and goal configurations, inside the joint limits; both become nodes.
    lower, upper : array of float, shape (D,)
        Joint limits; every node lies in ``[lower, upper]``.
    n_nodes : int
        M, the total number of nodes, start and goal included (paper: 210,000).
    k : int
        Number of nearest neighbours each node is joined to (paper: 15).
    n_waypoints : int
        m, the number of waypoints on the straight line (paper: 21).
    sigma : float, optional
        Variance of the kernel over waypoint indices; ``None`` for ``((m - 1) / 4)^2``.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    Roadmap
        Node 0 is the start, node M - 1 the goal, the samples in between ordered by waypoint.

    Raises
    ------
    InvalidParameterError
        Bad parameters, or a start or goal outside the joint limits.
    NoPathError
        The start and goal ended in different connected parts of the graph: raise ``k`` or
        ``n_nodes``.
    """
    k = check_param(_OWNER, "k", k, int, 1, None, closed="left")
    n_waypoints = check_param(_OWNER, "n_waypoints", n_waypoints, int, 2, None, closed="left")
    n_nodes = check_param(_OWNER, "n_nodes", n_nodes, int, max(k + 1, 2), None, closed="left")
    if sigma is None:
        sigma = default_sigma(n_waypoints)
    sigma = float(check_param(_OWNER, "sigma", sigma, float, 0, None))
    if not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            f"The 'rng' parameter of {_OWNER} must be a numpy.random.Generator. Got {rng!r} "
            "instead; pass numpy.random.default_rng(seed)."
        )
    start, goal, lower, upper = _check_limits(start, goal, lower, upper)
    k, n_waypoints, n_nodes = int(k), int(n_waypoints), int(n_nodes)

    # Algorithm 1: waypoints on the straight line, their covariances and their shares of samples.
    t = np.linspace(0.0, 1.0, n_waypoints)[:, None]
    waypoints = (1.0 - t) * start + t * goal
    variances = joint_variances(lower, upper)
    scales = waypoint_scales(n_waypoints, sigma)
    counts = waypoint_counts(n_nodes - 2, scales)

    samples = [start[None]]
    labels = [np.zeros(1, dtype=np.int64)]
    for i in range(n_waypoints):
        std = np.sqrt(scales[i] * variances)
        samples.append(_sample_inside(waypoints[i], std, int(counts[i]), lower, upper, rng))
        labels.append(np.full(int(counts[i]), i, dtype=np.int64))
    samples.append(goal[None])
    labels.append(np.full(1, n_waypoints - 1, dtype=np.int64))
    positions = np.concatenate(samples, axis=0)
    waypoint_index = np.concatenate(labels)

    indptr, heads, lengths = knn_csr(positions, k)
    graph = Graph(indptr, heads, node_features=np.ones((n_nodes, 1)), positions=positions)
    start_node, goal_node = 0, n_nodes - 1
    _check_connected(graph, start_node, goal_node, k, n_nodes)
    roadmap = Roadmap(
        graph=graph,
        start_node=start_node,
        goal_node=goal_node,
        waypoints=waypoints,
        waypoint_index=waypoint_index,
        lower=lower,
        upper=upper,
        variances=variances,
        scales=scales,
        counts=counts,
        k=k,
        sigma=sigma,
    )
    roadmap._lengths["lengths"] = lengths
    return roadmap


def _check_connected(graph: Graph, start: int, goal: int, k: int, n_nodes: int) -> None:
    adj = csr_matrix(
        (np.ones(graph.n_edges, dtype=np.int8), graph.heads, graph.indptr),
        shape=(graph.n_nodes, graph.n_nodes),
    )
    reached = breadth_first_order(adj, start, directed=True, return_predecessors=False)
    if not np.any(reached == goal):
        raise NoPathError(
            f"the sampled roadmap does not connect the start to the goal (k={k}, "
            f"n_nodes={n_nodes}; {reached.size} of {n_nodes} nodes reachable from the start): the "
            "graph is too sparse. Raise k or n_nodes."
        )
