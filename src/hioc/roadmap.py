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

Algorithm 1 itself is a figure of the paper; these steps follow its description in Sec. 3.1. Two
readings are ours. "A diagonal covariance based on the range of motion, the widest joint with unit
variance" is taken literally, variance proportional to range (not to its square). The paper does not
give ``sigma``; we default to ``((m - 1) / 4)^2`` (25 for ``m = 21``): the kernel's standard
deviation is a quarter of the line, so the end Gaussians get ``exp(-2) = 0.14`` of the middle one's
variance and samples.

A continuous demonstration ``xi_1 .. xi_T`` is then projected onto the graph by a modified Dijkstra
search (Eq. 3), see :func:`project_demonstration`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numba
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order
from scipy.spatial import cKDTree

from hioc._validation import check_param
from hioc.errors import InvalidDemonstrationError, InvalidParameterError, NoPathError
from hioc.graph import Demonstration, Graph
from hioc.planning import check_node

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_K",
    "DEFAULT_N_NODES",
    "DEFAULT_N_WAYPOINTS",
    "MAX_JOINT_RANGE",
    "Roadmap",
    "default_sigma",
    "edge_lengths",
    "joint_variances",
    "knn_csr",
    "knn_query",
    "project_demonstration",
    "projection_objective",
    "sample_roadmap",
    "symmetric_csr",
    "waypoint_counts",
    "waypoint_scales",
]

DEFAULT_N_NODES = 210_000
"""M, the number of nodes of the paper's graphs (002, Sec. 4.2)."""
DEFAULT_K = 15
"""k, the number of nearest neighbours each node is joined to (002, Sec. 4.2)."""
DEFAULT_N_WAYPOINTS = 21
"""m, the number of waypoints on the straight line from start to goal (002, Sec. 4.2)."""
DEFAULT_GAMMA = 1.0
"""gamma, the weight of the transition length in the projection (Eq. 3 of 002; not in the paper)."""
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
    edge_lengths : array of float, shape (E,)
        Joint-space length of every edge, ``||q_head - q_tail||`` (computed from the positions when
        not given); costs often scale with it.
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
    edge_lengths: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.graph, Graph) or self.graph.positions is None:
            raise InvalidParameterError(
                "Roadmap.graph must be a hioc.Graph with node positions (N, D); got "
                f"{type(self.graph).__name__}. Build roadmaps with sample_roadmap."
            )
        for name in ("waypoints", "waypoint_index", "lower", "upper", "variances", "scales"):
            object.__setattr__(self, name, np.asarray(getattr(self, name)))
        object.__setattr__(self, "counts", np.asarray(self.counts))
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
        for name in ("start_node", "goal_node"):
            node = getattr(self, name)
            if isinstance(node, bool) or not isinstance(node, int | np.integer):
                raise InvalidParameterError(f"Roadmap.{name} must be an int node id; got {node!r}.")
            if not 0 <= node < n:
                raise InvalidParameterError(
                    f"Roadmap.{name} must be a node id in [0, {n - 1}]; got {node}."
                )
            object.__setattr__(self, name, int(node))
        if self.start_node == self.goal_node:
            raise InvalidParameterError(
                f"Roadmap.start_node and goal_node are the same node ({self.start_node}); a roadmap "
                "joins two distinct configurations."
            )
        if self.edge_lengths is None:
            object.__setattr__(self, "edge_lengths", edge_lengths(self.graph))
        elif np.shape(self.edge_lengths) != (self.graph.n_edges,):
            raise InvalidParameterError(
                f"Roadmap.edge_lengths must have shape ({self.graph.n_edges},); got "
                f"{np.shape(self.edge_lengths)}."
            )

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

    def with_node_features(self, node_features: Any) -> Roadmap:
        """The same roadmap on a graph with other node features (N, d), e.g. the arm's features.

        The graph structure, positions and edge lengths are shared, not copied.
        """
        return replace(self, graph=self.graph.with_features(node_features=node_features))


# ---------------------------------------------------------------------- the recipe, step by step
def default_sigma(n_waypoints: int) -> float:
    """Our default kernel variance ``((m - 1) / 4)^2`` (the paper gives none): 25 for m = 21."""
    check_param("default_sigma", "n_waypoints", n_waypoints, int, 2, None, closed="left")
    return ((n_waypoints - 1) / 4.0) ** 2


def joint_variances(lower: Any, upper: Any) -> np.ndarray:
    """Diagonal of the base covariance ``Sigma`` (002, Sec. 3.1), shape (D,).

    ``Sigma_jj = r_j / max_j r_j`` with ``r_j = min(upper_j - lower_j, 2 pi)``: proportional to the
    joint's range of motion, capped at 2 pi, and 1 for the widest joint.

    Raises
    ------
    InvalidParameterError
        ``lower`` or ``upper`` is not a finite (D,) array, or a joint has ``upper <= lower`` (a zero
        range would give NaN variances).
    """
    lo = _as_joint_vector(lower, "lower")
    hi = _as_joint_vector(upper, "upper")
    if lo.size != hi.size:
        raise InvalidParameterError(
            f"lower and upper must have the same number of joints; got {lo.size} and {hi.size}."
        )
    _check_ordered(lo, hi)
    ranges = np.minimum(hi - lo, MAX_JOINT_RANGE)
    return ranges / ranges.max()


def _as_joint_vector(value: Any, name: str) -> np.ndarray:
    """``value`` as a finite float array (D,), D >= 1, or an InvalidParameterError naming it."""
    a = _as_numbers(value)
    if a is None:
        raise InvalidParameterError(
            f"{name} must be a 1-D array of joint values, shape (D,); got {value!r}."
        )
    if a.ndim != 1 or a.size < 1:
        raise InvalidParameterError(
            f"{name} must be a 1-D array of joint values, shape (D,); got shape {a.shape}."
        )
    if not np.all(np.isfinite(a)):
        raise InvalidParameterError(f"{name} must be finite; got {a.tolist()}.")
    return a


def _as_numbers(value: Any) -> np.ndarray | None:
    """``value`` as float64 if it holds ints or floats only; None for strings, booleans, ragged."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        return None
    if raw.dtype.kind in "iuf":
        return raw.astype(np.float64, copy=False)
    if raw.dtype.kind == "O" and not any(v is None or isinstance(v, bool | str) for v in raw.flat):
        try:
            return raw.astype(np.float64)
        except (TypeError, ValueError):
            return None
    return None


def _check_ordered(lo: np.ndarray, hi: np.ndarray) -> None:
    """Every joint needs a range of motion: upper strictly above lower."""
    bad = np.flatnonzero(hi <= lo)
    if bad.size:
        j = int(bad[0])
        what = "a zero range" if hi[j] == lo[j] else "a negative range"
        raise InvalidParameterError(
            f"joint {j} has lower limit {lo[j]:.6g} >= upper limit {hi[j]:.6g} ({what}); the "
            "upper limit must exceed the lower limit of every joint (lower < upper). Drop a fixed "
            "joint from the configuration or give it a range."
        )


def waypoint_scales(n_waypoints: int, sigma: float) -> np.ndarray:
    """Kernel factors ``s_i = exp(-(i - (m - 1) / 2)^2 / (2 sigma))``, shape (m,); 1 mid-line."""
    check_param("waypoint_scales", "n_waypoints", n_waypoints, int, 1, None, closed="left")
    check_param("waypoint_scales", "sigma", sigma, float, 0, None)
    i = np.arange(n_waypoints, dtype=np.float64)
    return np.exp(-((i - (n_waypoints - 1) / 2.0) ** 2) / (2.0 * sigma))


def waypoint_counts(n_samples: int, scales: np.ndarray) -> np.ndarray:
    """Split ``n_samples`` over the waypoints in proportion to ``scales`` (largest remainders).

    Returns an int array (m,) summing exactly to ``n_samples``.
    """
    check_param("waypoint_counts", "n_samples", n_samples, int, 0, None, closed="left")
    given = scales
    try:
        scales = np.asarray(scales, dtype=np.float64)
    except (TypeError, ValueError):
        scales = np.full(0, np.nan)
    if (
        scales.ndim != 1
        or scales.size == 0
        or not np.all(np.isfinite(scales))
        or np.any(scales < 0)
        or not scales.sum() > 0
    ):
        raise InvalidParameterError(
            "scales must be a 1-D array of finite, non-negative kernel factors with a positive "
            f"sum, one per waypoint (see waypoint_scales); got {given!r}."
        )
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
    if not isinstance(graph, Graph):
        raise InvalidParameterError(f"edge_lengths needs a hioc.Graph; got {type(graph).__name__}.")
    check_param("edge_lengths", "chunk", chunk, int, 1, None, closed="left")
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
        arrays[name] = _as_joint_vector(value, name)
    d = arrays["start"].size
    for name, a in arrays.items():
        if a.size != d:
            raise InvalidParameterError(
                f"start, goal, lower and upper must all have D = {d} joints (the size of start); "
                f"{name} has {a.size}."
            )
    if np.array_equal(arrays["start"], arrays["goal"]):
        raise InvalidParameterError(
            f"start and goal are the same configuration ({arrays['start'].tolist()}): the straight "
            "line of Algorithm 1 has zero length and no demonstration can be projected between "
            "two equal end nodes. Pass a goal different from the start."
        )
    lo, hi = arrays["lower"], arrays["upper"]
    _check_ordered(lo, hi)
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
        In ``1 .. N - 1``.

    Returns
    -------
    nbr : array of int, shape (N, k)
        Neighbour ids, nearest first; a point is never its own neighbour.
    dist : array of float, shape (N, k)
        Their Euclidean distances.
    """
    points = _check_points(points)
    n = points.shape[0]
    k = check_param("knn_query", "k", k, int, 1, n - 1, closed="both")
    # leafsize 32 and a sliding-midpoint tree measured fastest for 7-D roadmaps (hioc bench roadmap).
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


def _check_points(points: Any, name: str = "points") -> np.ndarray:
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        pts = None
    if pts is None or pts.ndim != 2 or pts.shape[0] < 2 or not np.all(np.isfinite(pts)):
        what = "not numbers" if pts is None else f"shape {pts.shape}"
        if pts is not None and pts.ndim == 2 and pts.shape[0] >= 2:
            what = "NaN or inf values"
        raise InvalidParameterError(
            f"{name} must be a finite (N, D) array of floats with N >= 2, one point per row; got "
            f"{what}."
        )
    return pts


def _check_neighbours(nbr: Any, dist: Any) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (N, k) of ids in [0, N) without self loops, and their lengths (N, k).

    Out-of-range ids would make scipy build an invalid CSR matrix and corrupt memory.
    """
    nb = np.asarray(nbr)
    if nb.ndim != 2 or not np.issubdtype(nb.dtype, np.integer):
        raise InvalidParameterError(
            f"nbr must be an int array (N, k) of neighbour ids; got shape {nb.shape} and dtype "
            f"{nb.dtype}."
        )
    n = nb.shape[0]
    d = np.asarray(dist, dtype=np.float64)
    if d.shape != nb.shape:
        raise InvalidParameterError(f"dist must have the shape of nbr, {nb.shape}; got {d.shape}.")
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


def _sample_nodes(
    start: np.ndarray,
    goal: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    n_nodes: int,
    n_waypoints: int,
    sigma: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, ...]:
    """The node configurations of Algorithm 1 (validated inputs).

    Returns ``positions (M, D)`` (start first, goal last, samples grouped by waypoint),
    ``waypoint_index (M,)``, ``waypoints (m, D)``, ``variances (D,)``, ``scales (m,)`` and
    ``counts (m,)``.
    """
    # Algorithm 1: waypoints on the straight line, their covariances and their shares of samples.
    t = np.linspace(0.0, 1.0, n_waypoints)[:, None]
    waypoints = (1.0 - t) * start + t * goal
    variances = joint_variances(lower, upper)
    scales = waypoint_scales(n_waypoints, sigma)
    counts = waypoint_counts(n_nodes - 2, scales)
    samples = [start[None]]
    labels = [np.zeros(1, dtype=np.int64)]
    for i in range(n_waypoints):
        std = np.sqrt(scales[i] * variances)  # Sigma_i = s_i Sigma
        samples.append(_sample_inside(waypoints[i], std, int(counts[i]), lower, upper, rng))
        labels.append(np.full(int(counts[i]), i, dtype=np.int64))
    samples.append(goal[None])
    labels.append(np.full(1, n_waypoints - 1, dtype=np.int64))
    positions = np.concatenate(samples, axis=0)
    return positions, np.concatenate(labels), waypoints, variances, scales, counts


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
        M, the total number of nodes, start and goal included (paper: 210,000); at least
        ``max(k + 1, n_waypoints + 2)``.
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
        Bad parameters, a start or goal outside the joint limits, or a start equal to the goal.
    NoPathError
        The start and goal ended in different connected parts of the graph: raise ``k`` or
        ``n_nodes``.
    """
    k = check_param(_OWNER, "k", k, int, 1, None, closed="left")
    n_waypoints = check_param(_OWNER, "n_waypoints", n_waypoints, int, 2, None, closed="left")
    # One rule for n_nodes: more than k (every node needs k other nodes to join), and the start, the
    # goal and on average one sample per waypoint Gaussian (Algorithm 1 draws M - 2 >= m samples).
    min_nodes = max(k + 1, n_waypoints + 2)
    try:
        n_nodes = check_param(_OWNER, "n_nodes", n_nodes, int, min_nodes, None, closed="left")
    except InvalidParameterError as exc:
        raise InvalidParameterError(
            f"{exc} A roadmap needs max(k + 1, n_waypoints + 2) = max({k + 1}, "
            f"{n_waypoints + 2}) = {min_nodes} nodes: more than k for the k nearest neighbours, "
            "and the start, the goal and one sample per waypoint. Raise n_nodes or lower k or "
            "n_waypoints."
        ) from None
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

    positions, waypoint_index, waypoints, variances, scales, counts = _sample_nodes(
        start, goal, lower, upper, n_nodes, n_waypoints, sigma, rng
    )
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
        edge_lengths=lengths,
    )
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


# ---------------------------------------------------------------------- projection (Eq. 3)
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
    pos = _check_points(positions, "positions")
    gamma = float(
        check_param("projection_objective", "gamma", gamma, float, 0, None, closed="left")
    )
    ids = np.asarray(nodes)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
        raise InvalidParameterError(
            f"nodes must be a 1-D int array of node ids (a path); got shape {ids.shape} and dtype "
            f"{ids.dtype}."
        )
    if ids.size and (ids.min() < 0 or ids.max() >= pos.shape[0]):
        bad = int(ids.max()) if ids.max() >= pos.shape[0] else int(ids.min())
        raise InvalidParameterError(
            f"nodes must be node ids in [0, {pos.shape[0] - 1}]; got {bad}."
        )
    nodes = ids.astype(np.int64)
    traj = _check_trajectory(trajectory, pos.shape[1])
    total, progress = 0.0, 0
    for prev, node in itertools.pairwise(nodes):
        dist = np.linalg.norm(traj[progress:] - pos[node], axis=1)
        step = int(np.argmin(dist))
        total += gamma * float(np.linalg.norm(pos[node] - pos[prev])) + float(dist[step])
        progress += step
    return total


def _check_trajectory(trajectory: Any, n_dims: int) -> np.ndarray:
    traj = _as_numbers(trajectory)
    if traj is None:
        raise InvalidDemonstrationError(
            f"a continuous demonstration must be a (T, {n_dims}) array of floats; got "
            f"{type(trajectory).__name__} that does not hold numbers only (strings, booleans or "
            "rows of different lengths)."
        )
    if traj.ndim != 2 or traj.shape[1] != n_dims or traj.shape[0] < 2:
        raise InvalidDemonstrationError(
            f"a continuous demonstration must have shape (T, {n_dims}) with T >= 2 points of the "
            f"graph's {n_dims} dimensions; got shape {traj.shape}. Pass one configuration per row."
        )
    bad = np.flatnonzero(~np.all(np.isfinite(traj), axis=1))
    if bad.size:
        raise InvalidDemonstrationError(
            f"the demonstration has non-finite values (NaN or inf) at point {int(bad[0])} (and "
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
