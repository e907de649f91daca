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
search (Eq. 3), see :func:`hioc.projection.project_demonstration` (importable from here too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hioc._validation import (
    as_float_array,
    check_memory,
    check_param,
    param_error,
)
from hioc.errors import InvalidParameterError, NoPathError
from hioc.graph import Graph
from hioc.neighbours import knn_csr, knn_query, symmetric_csr
from hioc.projection import DEFAULT_GAMMA, project_demonstration, projection_objective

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
    "roadmap_bytes",
    "sample_roadmap",
    "skip_roadmap",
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
    a = as_float_array(value, name, "(D,) of joint values")
    if a.ndim != 1 or a.size < 1:
        raise InvalidParameterError(
            f"{name} must be a 1-D array of joint values, shape (D,); got shape {a.shape}."
        )
    if not np.all(np.isfinite(a)):
        raise InvalidParameterError(f"{name} must be finite; got {a.tolist()}.")
    return a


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
    check_memory(
        16.0 * n_waypoints, f"n_waypoints = {n_waypoints:,}: that many scales", "Ask for fewer."
    )
    i = np.arange(n_waypoints, dtype=np.float64)
    return np.exp(-((i - (n_waypoints - 1) / 2.0) ** 2) / (2.0 * sigma))


def waypoint_counts(n_samples: int, scales: np.ndarray) -> np.ndarray:
    """Split ``n_samples`` over the waypoints in proportion to ``scales`` (largest remainders).

    Returns an int array (m,) summing exactly to ``n_samples``.
    """
    check_param("waypoint_counts", "n_samples", n_samples, int, 0, None, closed="left")
    given = scales
    scales = as_float_array(scales, "scales", "(m,), one kernel factor per waypoint")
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


def _roadmap_inputs(
    start: Any, goal: Any, lower: Any, upper: Any, n_nodes: Any, k: Any, n_waypoints: Any,
    sigma: Any, knn_eps: Any, rng: Any, progress: Any,
) -> tuple[Any, ...]:  # fmt: skip
    """:func:`sample_roadmap`'s arguments validated (its Raises), in its order."""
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
    knn_eps = float(check_param(_OWNER, "knn_eps", knn_eps, float, 0, None, closed="left"))
    if not isinstance(rng, np.random.Generator):
        raise param_error(
            _OWNER, "rng", "a numpy.random.Generator (numpy.random.default_rng(seed))", rng
        )
    if not isinstance(progress, (bool, np.bool_)):
        raise param_error(_OWNER, "progress", "a bool", progress)
    start, goal, lower, upper = _check_limits(start, goal, lower, upper)
    k, n_waypoints, n_nodes = int(k), int(n_waypoints), int(n_nodes)
    check_memory(
        roadmap_bytes(n_nodes, k, start.size),
        f"n_nodes = {n_nodes:,}: a roadmap of that many nodes with k = {k} in {start.size}-D",
        "Lower n_nodes or k.",
    )
    return start, goal, lower, upper, n_nodes, k, n_waypoints, sigma, knn_eps


def skip_roadmap(
    start: Any,
    goal: Any,
    lower: Any,
    upper: Any,
    *,
    n_nodes: int = DEFAULT_N_NODES,
    k: int = DEFAULT_K,
    n_waypoints: int = DEFAULT_N_WAYPOINTS,
    sigma: float | None = None,
    knn_eps: float = 0.0,
    rng: np.random.Generator,
) -> None:
    """Move ``rng`` on exactly as :func:`sample_roadmap` with these arguments would.

    Only the nodes are drawn (a few milliseconds for 210,000 of them), not the k-NN graph: a
    caller can hand a copy of ``rng`` to another process that builds the roadmap while it goes
    on drawing the next scene's from ``rng`` itself, and gets the same graphs as one process
    building them in turn. Raises what :func:`sample_roadmap` raises on bad arguments.
    """
    start, goal, lower, upper, n_nodes, k, n_waypoints, sigma, _ = _roadmap_inputs(
        start, goal, lower, upper, n_nodes, k, n_waypoints, sigma, knn_eps, rng, False
    )
    _sample_nodes(start, goal, lower, upper, n_nodes, n_waypoints, sigma, rng)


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
    knn_eps: float = 0.0,
    rng: np.random.Generator,
    progress: bool = True,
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
    knn_eps : float
        0 (the default) joins every node to its exact k nearest neighbours; ``knn_eps > 0`` to
        ones found by an approximate search, the ``j``-th at most ``1 + knn_eps`` times as far as
        the true ``j``-th (:func:`hioc.neighbours.knn_query`; 0.5 takes 0.38 of the exact search's
        CPU on a 210,000-node 7-D roadmap and keeps 97.7 % of its edges). Draws the same nodes.
    rng : numpy.random.Generator
        Source of randomness (only the nodes are drawn from it).
    progress : bool
        Show progress of the k-NN search on a terminal (never in CI or a pipe).

    Returns
    -------
    Roadmap
        Node 0 is the start, node M - 1 the goal, the samples in between ordered by waypoint.

    Raises
    ------
    InvalidParameterError
        Bad parameters, a start or goal outside the joint limits, a start equal to the goal, or a
        roadmap too large for this machine's memory (the estimate is in the message).
    NoPathError
        The start and goal ended in different connected parts of the graph: raise ``k`` or
        ``n_nodes``.
    """
    start, goal, lower, upper, n_nodes, k, n_waypoints, sigma, knn_eps = _roadmap_inputs(
        start, goal, lower, upper, n_nodes, k, n_waypoints, sigma, knn_eps, rng, progress
    )
    positions, waypoint_index, waypoints, variances, scales, counts = _sample_nodes(
        start, goal, lower, upper, n_nodes, n_waypoints, sigma, rng
    )
    indptr, heads, lengths = knn_csr(positions, k, eps=knn_eps, progress=progress)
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


def roadmap_bytes(n_nodes: int, k: int, n_dims: int) -> float:
    """Estimated peak memory (bytes) of :func:`sample_roadmap` for M nodes, k neighbours, D joints.

    The k-NN search holds ``(k + 1)`` distances and ids per node (and their reordered copies), the
    symmetrisation up to ``2 k`` edges per node in three sparse matrices, and the positions sit in
    the tree and the graph.
    """
    return float(n_nodes) * (24.0 * n_dims + 40.0 * (k + 1) + 80.0 * k)


def _check_connected(graph: Graph, start: int, goal: int, k: int, n_nodes: int) -> None:
    reached = graph.reachable_from(start)
    if not reached[goal]:
        raise NoPathError(
            f"the sampled roadmap does not connect the start to the goal (k={k}, "
            f"n_nodes={n_nodes}; {int(reached.sum())} of {n_nodes} nodes reachable from the start): "
            "the graph is too sparse. Raise k or n_nodes."
        )
