"""Tests of hioc.roadmap: Algorithm 1 of paper 002 (sampling) and Eq. 3 (projection)."""

from __future__ import annotations

import heapq
import itertools

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import stats

from hioc import Demonstration, Graph, InvalidDemonstrationError, InvalidParameterError, NoPathError
from hioc.roadmap import (
    DEFAULT_K,
    DEFAULT_N_NODES,
    DEFAULT_N_WAYPOINTS,
    Roadmap,
    default_sigma,
    edge_lengths,
    joint_variances,
    knn_csr,
    knn_query,
    project_demonstration,
    projection_objective,
    sample_roadmap,
    skip_roadmap,
    symmetric_csr,
    waypoint_counts,
    waypoint_scales,
)

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------- independent references
def objective(pos: np.ndarray, nodes, demo: np.ndarray, gamma: float) -> float:
    """Eq. 3 of 002 summed over a path, written out literally (progress starts at xi_s)."""
    total, p = 0.0, 0
    for a, b in itertools.pairwise(nodes):
        dists = [float(np.sqrt(np.sum((pos[b] - demo[j]) ** 2))) for j in range(p, len(demo))]
        best = min(range(len(dists)), key=lambda i: (dists[i], i))
        total += gamma * float(np.sqrt(np.sum((pos[b] - pos[a]) ** 2))) + dists[best]
        p += best
    return total


def to_networkx(graph: Graph) -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(range(graph.n_nodes))
    g.add_edges_from(zip(graph.tails.tolist(), graph.heads.tolist(), strict=True))
    return g


def product_dijkstra(graph: Graph, demo: np.ndarray, gamma: float, start: int, goal: int) -> float:
    """Plain Dijkstra over every (vertex, progress) state, without the dominance pruning."""
    pos = graph.positions
    dist = {(start, 0): 0.0}
    heap = [(0.0, start, 0)]
    done = set()
    while heap:
        c, v, p = heapq.heappop(heap)
        if (v, p) in done:
            continue
        done.add((v, p))
        if v == goal:
            return c
        for u in graph.successors(v):
            d = np.linalg.norm(demo[p:] - pos[u], axis=1)
            q = p + int(np.argmin(d))
            nc = c + gamma * float(np.linalg.norm(pos[u] - pos[v])) + float(d.min())
            if nc < dist.get((int(u), q), np.inf):
                dist[(int(u), q)] = nc
                heapq.heappush(heap, (nc, int(u), q))
    return np.inf


def small_graph(points: np.ndarray, k: int) -> Graph:
    indptr, heads, _ = knn_csr(points, k)
    return Graph(indptr, heads, node_features=np.ones((len(points), 1)), positions=points)


# ---------------------------------------------------------------------- sampling (Algorithm 1)
@st.composite
def problems(draw):
    d = draw(st.integers(1, 4))
    lower = np.array([draw(st.floats(-4.0, 0.0)) for _ in range(d)]) - 0.5
    upper = np.array([draw(st.floats(0.0, 8.0)) for _ in range(d)]) + 0.5
    u = np.array([[draw(st.floats(0.0, 1.0)) for _ in range(d)] for _ in range(2)])
    start, goal = (np.clip(lower + v * (upper - lower), lower, upper) for v in u)
    assume(not np.array_equal(start, goal))  # refused by sample_roadmap (tested below)
    n_nodes = draw(st.integers(40, 400))
    k = draw(st.integers(4, 8))
    m = draw(st.integers(2, 25))
    return start, goal, lower, upper, n_nodes, k, m, draw(st.integers(0, 2**31))


@SETTINGS
@given(problems())
def test_roadmap_invariants(problem):
    start, goal, lower, upper, n_nodes, k, m, seed = problem
    try:
        rm = sample_roadmap(
            start, goal, lower, upper, n_nodes=n_nodes, k=k, n_waypoints=m,
            rng=np.random.default_rng(seed),
        )  # fmt: skip
    except NoPathError:
        assume(False)  # a sparse draw that does not connect; tested on its own below
    g, pos = rm.graph, rm.positions
    assert isinstance(rm, Roadmap)
    assert g.n_nodes == n_nodes == pos.shape[0]
    assert pos.shape[1] == start.size
    np.testing.assert_array_equal(pos[rm.start_node], start)
    np.testing.assert_array_equal(pos[rm.goal_node], goal)
    assert np.all(pos >= lower) and np.all(pos <= upper)
    # Symmetric, no self loops, no parallel edges (the constructor refuses them), degree >= k.
    fwd = set(zip(g.tails.tolist(), g.heads.tolist(), strict=True))
    assert fwd == {(b, a) for a, b in fwd}
    assert not np.any(g.tails == g.heads)
    assert g.out_degree.min() >= k
    # Every node's k nearest other nodes are among its neighbours.
    d2 = np.sum((pos[:, None, :] - pos[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    nearest = np.argsort(d2, axis=1, kind="stable")[:, :k]
    for u in range(0, n_nodes, max(1, n_nodes // 25)):
        assert set(nearest[u].tolist()) <= set(g.successors(u).tolist())
    # Bookkeeping of the mixture.
    assert rm.counts.sum() == n_nodes - 2
    assert np.array_equal(np.bincount(rm.waypoint_index[1:-1], minlength=m), rm.counts)
    assert rm.waypoint_index[rm.start_node] == 0 and rm.waypoint_index[rm.goal_node] == m - 1
    np.testing.assert_allclose(rm.waypoints[0], start)
    np.testing.assert_allclose(rm.waypoints[-1], goal)
    np.testing.assert_allclose(rm.edge_lengths, np.linalg.norm(pos[g.heads] - pos[g.tails], axis=1))
    np.testing.assert_allclose(edge_lengths(g), rm.edge_lengths)
    np.testing.assert_array_equal(g.node_features, np.ones((n_nodes, 1)))


def test_defaults_are_the_papers():
    assert (DEFAULT_N_NODES, DEFAULT_K, DEFAULT_N_WAYPOINTS) == (210_000, 15, 21)


def test_covariance_and_kernel():
    # Ranges 1, 4 and 10 (capped at 2 pi): the widest joint gets unit variance.
    v = joint_variances([0.0, -2.0, -5.0], [1.0, 2.0, 5.0])
    np.testing.assert_allclose(v, [1 / (2 * np.pi), 4 / (2 * np.pi), 1.0])
    s = waypoint_scales(21, 25.0)
    assert s.argmax() == 10 and s[10] == 1.0
    np.testing.assert_allclose(s, s[::-1])
    np.testing.assert_allclose(s[0], np.exp(-100 / 50))
    c = waypoint_counts(1000, s)
    assert c.sum() == 1000 and np.all(np.abs(c - 1000 * s / s.sum()) < 1)


@pytest.mark.parametrize(
    ("lower", "upper", "match"),
    [
        ([0.0, 0.0], [0.0, 0.0], r"joint 0 has lower limit 0 >= upper limit 0 \(a zero range\)"),
        ([-1.0, 0.5], [1.0, 0.5], r"joint 1 .* zero range\); the upper limit must exceed"),
        ([-1.0, 2.0], [1.0, 1.0], r"joint 1 .* negative range"),
        ([-1.0, np.nan], [1.0, 1.0], r"lower must be finite"),
        ([-1.0, 0.0], [1.0], r"same number of joints; got 2 and 1"),
        (
            ["a", "b"],
            [1.0, 1.0],
            r"lower must be an array of numbers of shape \(D,\) of joint values",
        ),
    ],
)
def test_joint_variances_refuse_empty_or_bad_ranges(lower, upper, match):
    # A zero range would divide by zero (NaN variances, or a NaN-free but degenerate Gaussian).
    with pytest.raises(InvalidParameterError, match=match):
        joint_variances(lower, upper)


def test_sample_statistics_match_the_truncated_mixture():
    # Each waypoint's samples are N(w_i, s_i Sigma) cut to the box, a product of truncated normals.
    lower, upper = np.array([-1.5, -3.0]), np.array([1.5, 4.0])
    start, goal = np.array([-1.0, -2.0]), np.array([1.2, 3.0])
    m, sigma, n = 5, 1.5, 40_002
    rm = sample_roadmap(
        start, goal, lower, upper, n_nodes=n, k=3, n_waypoints=m, sigma=sigma,
        rng=np.random.default_rng(7),
    )  # fmt: skip
    var = joint_variances(lower, upper)
    np.testing.assert_allclose(var, [3 / (2 * np.pi), 1.0])
    scales = waypoint_scales(m, sigma)
    np.testing.assert_array_equal(rm.counts, waypoint_counts(n - 2, scales))
    assert rm.counts[2] > rm.counts[1] > rm.counts[0]
    pos, idx = rm.positions[1:-1], rm.waypoint_index[1:-1]
    for i in range(m):
        x = pos[idx == i]
        sd = np.sqrt(scales[i] * var)
        mean = rm.waypoints[i]
        a, b = (lower - mean) / sd, (upper - mean) / sd
        t_mean = stats.truncnorm.mean(a, b, loc=mean, scale=sd)
        t_var = stats.truncnorm.var(a, b, loc=mean, scale=sd)
        t_std = np.sqrt(t_var)
        se = t_std / np.sqrt(len(x))
        assert np.all(np.abs(x.mean(axis=0) - t_mean) < 5 * se)
        assert np.all(np.abs(x.var(axis=0) / t_var - 1) < 5 * np.sqrt(2 / len(x)) + 0.01)
        for j in range(2):  # the whole marginal, not only two moments
            ks = stats.kstest(x[:, j], stats.truncnorm(a[j], b[j], loc=mean[j], scale=sd[j]).cdf)
            assert ks.pvalue > 1e-4


def test_knn_csr_matches_networkx_reference():
    pts = np.random.default_rng(3).normal(size=(400, 3))
    k = 5
    indptr, heads, lengths = knn_csr(pts, k)
    d2 = np.sum((pts[:, None] - pts[None]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    ref = nx.Graph()
    for u, row in enumerate(np.argsort(d2, axis=1)[:, :k]):
        ref.add_edges_from((u, int(v)) for v in row)
    a = nx.to_scipy_sparse_array(ref, nodelist=range(len(pts)), format="csr")
    a.sort_indices()
    np.testing.assert_array_equal(indptr, a.indptr)
    np.testing.assert_array_equal(heads, a.indices)
    tails = np.repeat(np.arange(len(pts)), np.diff(indptr))
    np.testing.assert_allclose(lengths, np.sqrt(d2[tails, heads]))


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(20, 300),
    d=st.integers(1, 7),
    k=st.integers(1, 12),
    eps=st.sampled_from([0.1, 0.5, 1.0, 3.0]),
)
def test_approximate_knn_keeps_its_distance_bound(seed, n, d, k, eps):
    # cKDTree's guarantee: the j-th neighbour returned is within (1 + eps) of the true j-th.
    pts = np.random.default_rng(seed).normal(size=(n, d))
    k = min(k, n - 1)
    nbr, dist = knn_query(pts, k, eps=eps)
    d2 = np.sum((pts[:, None] - pts[None]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    true = np.sqrt(np.sort(d2, axis=1)[:, :k])
    rows = np.arange(n)[:, None]
    assert np.all(nbr != rows)  # never a point itself
    assert all(len(set(r)) == k for r in nbr.tolist())  # k distinct neighbours
    np.testing.assert_allclose(dist, np.sqrt(d2[rows, nbr]), rtol=1e-12, atol=1e-12)
    assert np.all(dist <= (1 + eps) * true * (1 + 1e-12) + 1e-12)
    assert np.all(dist >= true * (1 - 1e-12) - 1e-12)  # none nearer than the exact ones


def test_approximate_roadmap_draws_the_same_nodes_and_nearly_the_same_edges():
    exact = sample_roadmap(*ARGS, n_nodes=3000, k=8, rng=np.random.default_rng(6))
    approx = sample_roadmap(*ARGS, n_nodes=3000, k=8, knn_eps=0.5, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(exact.positions, approx.positions)
    pairs = [set(zip(np.repeat(np.arange(r.n_nodes), np.diff(r.graph.indptr)).tolist(),
                     r.graph.heads.tolist(), strict=True)) for r in (exact, approx)]  # fmt: skip
    assert len(pairs[0] & pairs[1]) / len(pairs[0]) > 0.9
    with pytest.raises(InvalidParameterError, match="'knn_eps' parameter of sample_roadmap"):
        sample_roadmap(*ARGS, n_nodes=300, k=4, knn_eps=-0.1, rng=np.random.default_rng(0))


def test_skip_roadmap_moves_the_rng_as_sample_roadmap_does():
    built, skipped = np.random.default_rng(9), np.random.default_rng(9)
    sample_roadmap(*ARGS, n_nodes=500, k=5, rng=built)
    skip_roadmap(*ARGS, n_nodes=500, k=5, rng=skipped)
    assert skipped.bit_generator.state == built.bit_generator.state


def test_with_node_features_shares_the_structure():
    rm = sample_roadmap(*ARGS, n_nodes=120, k=4, rng=np.random.default_rng(4))
    feats = np.column_stack([np.ones(120), np.linalg.norm(rm.positions, axis=1)])
    rm2 = rm.with_node_features(feats)
    assert rm2.graph.heads is rm.graph.heads and rm2.edge_lengths is rm.edge_lengths
    assert rm2.graph.n_features == 2 and rm2.start_node == rm.start_node
    proj = project_demonstration(rm2, rm.positions[[0, -1]])
    assert proj.graph is rm2.graph
    with pytest.raises(InvalidParameterError, match=r"Roadmap.edge_lengths must have shape"):
        Roadmap(**{**rm.__dict__, "edge_lengths": np.zeros(3)})


def test_roadmap_is_reproducible_from_the_seed():
    args = ([0.0, 0.0], [1.0, 2.0], [-3.0, -3.0], [3.0, 3.0])
    a = sample_roadmap(*args, n_nodes=300, k=5, rng=np.random.default_rng(1))
    b = sample_roadmap(*args, n_nodes=300, k=5, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.graph.heads, b.graph.heads)


# ---------------------------------------------------------------------- projection (Eq. 3)
@st.composite
def projection_problems(draw):
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(5, 11))
    d = draw(st.integers(1, 3))
    pts = rng.uniform(-1, 1, size=(n, d))
    demo = rng.uniform(-1, 1, size=(draw(st.integers(2, 7)), d))
    gamma = draw(st.sampled_from([0.0, 0.3, 1.0, 2.5]))
    return pts, demo, gamma, draw(st.integers(2, 4))


@SETTINGS
@given(projection_problems())
def test_projection_equals_brute_force_over_simple_paths(problem):
    pts, demo, gamma, k = problem
    graph = small_graph(pts, min(k, len(pts) - 1))
    start, goal = 0, len(pts) - 1
    g = to_networkx(graph)
    assume(nx.has_path(g, start, goal))
    costs = [objective(pts, p, demo, gamma) for p in nx.all_simple_paths(g, start, goal)]
    proj = project_demonstration(graph, demo, gamma=gamma, start=start, goal=goal)
    assert isinstance(proj, Demonstration)
    nodes = proj.nodes
    assert nodes[0] == start and nodes[-1] == goal
    assert len(set(nodes.tolist())) == len(nodes)  # a simple path
    assert objective(pts, nodes, demo, gamma) == pytest.approx(min(costs), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("seed", [770, 3400, 9673])
def test_projection_needs_states_with_progress(seed):
    # Instances (found by a search over 20,000 seeds) where searching over vertices alone, keeping
    # one settled state per vertex, misses the optimum: a vertex reached cheaply with much progress
    # along the demonstration must be revisited with less progress. Brute force decides.
    rng = np.random.default_rng(seed)
    n, d = int(rng.integers(5, 12)), int(rng.integers(1, 3))
    pts = rng.uniform(-1, 1, (n, d))
    demo = rng.uniform(-1, 1, (int(rng.integers(2, 8)), d))
    gamma, k = float(rng.choice([0.0, 0.3, 1.0])), int(rng.integers(2, 5))
    graph = small_graph(pts, min(k, n - 1))
    paths = nx.all_simple_paths(to_networkx(graph), 0, n - 1)
    best = min(objective(pts, p, demo, gamma) for p in paths)
    proj = project_demonstration(graph, demo, gamma=gamma, start=0, goal=n - 1)
    assert objective(pts, proj.nodes, demo, gamma) == pytest.approx(best, rel=1e-9, abs=1e-12)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([0.0, 0.5, 2.0]))
def test_projection_equals_unpruned_product_dijkstra(seed, gamma):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, size=(250, 2))
    graph = small_graph(pts, 5)
    t = np.linspace(0, 1, 25)[:, None]
    demo = (1 - t) * pts[0] + t * pts[-1] + 0.4 * np.sin(np.pi * t) * rng.normal(size=2)
    g = to_networkx(graph)
    assume(nx.has_path(g, 0, 249))
    proj = project_demonstration(graph, demo, gamma=gamma, start=0, goal=249)
    ref = product_dijkstra(graph, demo, gamma, 0, 249)
    assert objective(pts, proj.nodes, demo, gamma) == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_demonstration_along_a_graph_path_projects_onto_it():
    # With gamma = 0 the objective is a sum of distances: a demonstration that visits the nodes of
    # a graph path in order has cost 0 on that path and only there.
    rm = sample_roadmap([-2, -1], [2, 1], [-3, -3], [3, 3], n_nodes=500, k=6,
                        rng=np.random.default_rng(5))  # fmt: skip
    lengths = rm.edge_lengths
    path = nx.shortest_path(to_networkx(rm.graph), rm.start_node, rm.goal_node)
    demo = rm.positions[path]
    proj = project_demonstration(rm, demo, gamma=0.0)
    assert proj.nodes.tolist() == path
    assert objective(rm.positions, proj.nodes, demo, 0.0) == 0.0
    # A large gamma makes the projection the shortest path in joint space.
    far = project_demonstration(rm, demo[::-1], gamma=1e6)
    g = nx.DiGraph()
    tails, heads = rm.graph.tails.tolist(), rm.graph.heads.tolist()
    g.add_weighted_edges_from(zip(tails, heads, lengths, strict=True))
    best = nx.shortest_path_length(g, rm.start_node, rm.goal_node, weight="weight")
    assert far.cost(lengths) == pytest.approx(best, rel=1e-9)


def test_projection_of_a_roadmap_demo_in_7d_is_a_valid_close_path():
    lower = np.array([-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0])
    upper = -lower + np.array([0, 0, 0, 2.2, -3.52, 0, 0])
    start, goal = np.zeros(7), np.array([1.0, -0.5, 0.5, 1.0, 0.5, 0.3, -1.0])
    rm = sample_roadmap(start, goal, lower, upper, n_nodes=3000, k=10,
                        rng=np.random.default_rng(2))  # fmt: skip
    t = np.linspace(0, 1, 40)[:, None]
    demo = (1 - t) * start + t * goal + 0.5 * np.sin(np.pi * t)
    proj = project_demonstration(rm, demo)
    assert proj.graph is rm.graph
    assert proj.start == rm.start_node and proj.goal == rm.goal_node
    # The projection is at least as close to the demonstration as the joint-space shortest path.
    near = project_demonstration(rm, demo, gamma=0.0)
    line = project_demonstration(rm, demo, gamma=1e6)
    assert objective(rm.positions, near.nodes, demo, 0.0) <= objective(
        rm.positions, line.nodes, demo, 0.0
    )


def test_graph_defaults_to_the_nodes_nearest_the_ends():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    graph = Graph.from_edges(4, [0, 1, 1, 2, 2, 3], [1, 0, 2, 1, 3, 2],
                             node_features=np.ones((4, 1)), positions=pts)  # fmt: skip
    proj = project_demonstration(graph, [[2.9, 0.1], [0.1, 0.0]])
    assert proj.nodes.tolist() == [3, 2, 1, 0]


# ---------------------------------------------------------------------- errors
ARGS = (np.zeros(2), np.ones(2), -np.full(2, 3.0), np.full(2, 3.0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"k": 0}, r"The 'k' parameter of sample_roadmap must be an int in \[1, inf\). Got 0 inst"),
        ({"k": 2.5}, r"'k' parameter of sample_roadmap must be an int"),
        ({"n_nodes": 5, "k": 5, "n_waypoints": 3}, r"'n_nodes' .* must be an int in \[6, inf"),
        # One rule, max(k + 1, n_waypoints + 2), whichever of the two binds.
        (
            {"n_nodes": 5, "k": 2},
            r"^The 'n_nodes' parameter of sample_roadmap must be an int in \[23, inf\)\. Got 5 "
            r"instead\. .*max\(k \+ 1, n_waypoints \+ 2\) = max\(3, 23\)",
        ),
        (
            {"n_nodes": 10, "k": 20},
            r"^The 'n_nodes' parameter of sample_roadmap must be an int in \[23, inf\)\. Got 10 ",
        ),
        (
            {"n_nodes": 10, "k": 20, "n_waypoints": 3},
            r"must be an int in \[21, inf\)\. Got 10 instead\. .* = max\(21, 5\)",
        ),
        ({"n_waypoints": 1}, r"'n_waypoints' parameter .* in \[2, inf\)\. Got 1 instead"),
        ({"sigma": 0.0}, r"'sigma' parameter of sample_roadmap must be a float in \(0, inf\)"),
        ({"rng": 3}, r"'rng' parameter of sample_roadmap must be a numpy.random.Generator"),
    ],
)
def test_bad_parameters(kwargs, match):
    params = {"n_nodes": 50, "k": 4, "rng": np.random.default_rng(0), **kwargs}
    with pytest.raises(InvalidParameterError, match=match):
        sample_roadmap(*ARGS, **params)


@pytest.mark.parametrize(
    ("which", "value", "match"),
    [
        (0, [0.0, 3.5], r"start configuration is outside the joint limits: joint 1 is 3\.5"),
        (1, [-4.0, 0.0], r"goal configuration is outside the joint limits: joint 0 is -4"),
        (1, [0.0, 0.0, 0.0], r"must all have D = 2 joints"),
        (2, [0.0, -3.0], r"joint 0 has lower limit 0 >= upper limit"),
        (0, [np.nan, 0.0], r"start must be finite"),
    ],
)
def test_bad_configurations(which, value, match):
    args = list(ARGS)
    if which == 2:
        args[2], args[3] = np.array([0.0, -3.0]), np.array([0.0, 3.0])
    else:
        args[which] = np.array(value)
    with pytest.raises(InvalidParameterError, match=match):
        sample_roadmap(*args, n_nodes=50, k=4, rng=np.random.default_rng(0))


def test_configurations_must_be_numbers():
    # Before: booleans and numeric strings were read as numbers ([True, False] -> [1.0, 0.0]).
    for start in ([True, False], ["0.5", "0.5"]):
        with pytest.raises(
            InvalidParameterError,
            match=r"^start must be an array of numbers of shape \(D,\) of joint val",
        ):
            sample_roadmap(start, *ARGS[1:], n_nodes=50, k=4, rng=np.random.default_rng(0))
    rm = sample_roadmap(*ARGS, n_nodes=50, k=4, rng=np.random.default_rng(0))
    with pytest.raises(
        InvalidDemonstrationError,
        match=r"^trajectory must be an array of numbers of shape \(T, 2\)",
    ):
        project_demonstration(rm, [["0", "0"], ["1", "1"]])


def test_start_equal_to_goal_is_refused():
    # project_demonstration refuses start == goal; the roadmap of such a task is refused up front.
    with pytest.raises(InvalidParameterError, match=r"start and goal are the same configuration"):
        sample_roadmap(np.ones(2), np.ones(2), *ARGS[2:], n_nodes=50, k=4,
                       rng=np.random.default_rng(0))  # fmt: skip


def test_smallest_allowed_roadmap_is_accepted():
    # n_nodes = max(k + 1, n_waypoints + 2) is the boundary of the rule, on both of its sides.
    for k, m in ((4, 21), (30, 5)):
        n = max(k + 1, m + 2)
        rm = sample_roadmap(*ARGS, n_nodes=n, k=k, n_waypoints=m, rng=np.random.default_rng(0))
        assert rm.n_nodes == n
        with pytest.raises(InvalidParameterError, match=rf"\[{n}, inf\)\. Got {n - 1} instead"):
            sample_roadmap(*ARGS, n_nodes=n - 1, k=k, n_waypoints=m, rng=np.random.default_rng(0))


def test_too_sparse_roadmap_raises_no_path():
    # A 1-NN graph falls apart into small pieces (mostly mutual nearest pairs).
    with pytest.raises(NoPathError, match=r"too sparse\. Raise k or n_nodes"):
        sample_roadmap([-2.5, -2.5], [2.5, 2.5], [-3, -3], [3, 3], n_nodes=300, k=1,
                       rng=np.random.default_rng(0))  # fmt: skip


def test_projection_errors():
    rm = sample_roadmap(*ARGS, n_nodes=100, k=5, rng=np.random.default_rng(0))
    with pytest.raises(InvalidDemonstrationError, match=r"shape \(T, 2\).*got shape \(5, 3\)"):
        project_demonstration(rm, np.zeros((5, 3)))
    with pytest.raises(InvalidDemonstrationError, match=r"got shape \(1, 2\)"):
        project_demonstration(rm, np.zeros((1, 2)))
    bad = np.zeros((5, 2))
    bad[3, 1] = np.nan
    with pytest.raises(InvalidDemonstrationError, match=r"non-finite values .* at point 3"):
        project_demonstration(rm, bad)
    with pytest.raises(InvalidParameterError, match=r"'gamma' parameter .* \[0, inf\)\. Got -1"):
        project_demonstration(rm, np.zeros((5, 2)), gamma=-1.0)
    # Node ids are checked by hioc.planning.check_node, as everywhere else in the library.
    with pytest.raises(InvalidParameterError, match=r"^goal node 100 is not a node of the graph "
                       r"\(ids 0\.\.99\)\.$"):  # fmt: skip
        project_demonstration(rm, np.zeros((5, 2)), goal=100)
    with pytest.raises(InvalidParameterError, match=r"^start node -1 is not a node of the graph"):
        project_demonstration(rm, np.zeros((5, 2)), start=-1)
    for bad_id in (1.0, True, "3"):
        with pytest.raises(InvalidParameterError, match=r"^start must be an int node id; got"):
            project_demonstration(rm, np.zeros((5, 2)), start=bad_id)
    with pytest.raises(InvalidParameterError, match=r"same node"):
        project_demonstration(rm, np.zeros((5, 2)), goal=rm.start_node)
    no_pos = Graph.from_edges(2, [0, 1], [1, 0], node_features=np.ones((2, 1)))
    with pytest.raises(InvalidParameterError, match=r"needs node positions"):
        project_demonstration(no_pos, np.zeros((5, 1)))
    # Two components: the goal cannot be reached.
    split = Graph.from_edges(4, [0, 1, 2, 3], [1, 0, 3, 2], node_features=np.ones((4, 1)),
                             positions=np.arange(8.0).reshape(4, 2))  # fmt: skip
    with pytest.raises(NoPathError, match=r"too sparse .* larger k or n_nodes"):
        project_demonstration(split, np.zeros((3, 2)), start=0, goal=3)


def test_every_combination_of_tiny_path_counts_is_simple():
    # On a complete graph the projection is still a simple path of at least one step.
    pts = np.random.default_rng(0).normal(size=(6, 2))
    graph = small_graph(pts, 5)
    for s, g in itertools.permutations(range(6), 2):
        nodes = project_demonstration(graph, pts[[s, g]], start=s, goal=g).nodes
        assert nodes[0] == s and nodes[-1] == g and len(set(nodes.tolist())) == len(nodes)


# ---------------------------------------------------------------------- the 2-D pictures
def test_roadmap_2d_showcase_writes_its_results(tmp_path):
    from hioc.showcase import roadmap_2d

    config = roadmap_2d.Config.quick()
    assert config.seed == 0 and roadmap_2d.Config().n_nodes == 1000 and roadmap_2d.Config().k == 5
    result = roadmap_2d.run(config, progress=False)
    paths = result.write(tmp_path)
    names = {p.name for p in paths}
    assert {"results.json", "results.md", "roadmap_2d_gaussians.png"} <= names
    assert all(p.stat().st_size > 0 for p in paths)
    s = result.summary()
    # The projection hugs the demonstration; the shortest path need not.
    assert s["projection"]["eq3_objective"] <= s["shortest_path"]["eq3_objective"]
    assert s["projection"]["mean_distance_to_demo"] < s["shortest_path"]["mean_distance_to_demo"]
    assert "Fig. 3" in (tmp_path / "results.md").read_text()


@pytest.mark.parametrize(
    ("config", "match"),
    [
        # Before: raw numpy "expected non-negative integer" / SeedSequence TypeError.
        ({"seed": -1}, r"'seed' parameter of roadmap_2d.Config must be an int in \[0, inf\)"),
        ({"seed": "a"}, r"'seed' parameter of roadmap_2d.Config .* Got 'a' instead"),
        # Before: an infinite bend gave a NaN demonstration, blamed on the demonstration.
        ({"bend": float("inf")}, r"'bend' parameter of roadmap_2d.Config .* Got inf instead"),
        (None, r"'config' parameter of roadmap-2d must be a roadmap_2d\.Config or None"),
    ],
)
def test_roadmap_2d_showcase_rejects_bad_settings(config, match):
    from hioc.showcase import roadmap_2d

    cfg = "quick" if config is None else roadmap_2d.Config(n_nodes=300, **config)
    with pytest.raises(InvalidParameterError, match=match):
        roadmap_2d.run(cfg)


def test_roadmap_2d_demo_checks_its_arguments():
    from hioc.showcase import roadmap_2d

    with pytest.raises(InvalidParameterError, match=r"'n_points' parameter of make_demo .* Got -3"):
        roadmap_2d.make_demo(-3, 0.5)
    with pytest.raises(InvalidParameterError, match=r"'n_points' parameter of make_demo .* Got 1 "):
        roadmap_2d.make_demo(1, 0.5)  # a one-point demonstration cannot be projected
    with pytest.raises(InvalidParameterError, match=r"'bend' parameter of make_demo .* Got nan"):
        roadmap_2d.make_demo(5, float("nan"))
    with pytest.raises(InvalidParameterError, match=r"'bend' parameter of make_demo .* Got inf"):
        roadmap_2d.make_demo(5, float("inf"))


# ---------------------------------------------------------------------- the public kernels' checks
def test_knn_kernels_refuse_k_at_least_n():
    # Before: with k >= N the KD-tree pads with index N, and symmetric_csr built a CSR matrix with
    # out-of-range columns: the interpreter aborted with a heap corruption (free(): invalid size).
    pts = np.random.default_rng(0).random((10, 2))
    for fn in (knn_csr, knn_query):
        with pytest.raises(InvalidParameterError, match=r"'k' parameter of knn_query must be an "
                           r"int in \[1, 9\]\. Got 10 instead"):  # fmt: skip
            fn(pts, 10)
        with pytest.raises(InvalidParameterError, match=r"'k' parameter of knn_query .* Got 0"):
            fn(pts, 0)
    with pytest.raises(InvalidParameterError, match=r"^points holds NaN or inf"):
        knn_query(np.full((10, 2), np.nan), 3)
    with pytest.raises(InvalidParameterError, match=r"^points must have shape \(N, D\)"):
        knn_query(np.arange(5.0), 2)
    with pytest.raises(InvalidParameterError, match=r"^points must have shape \(N, D\) with at "):
        knn_query(np.zeros((1, 2)), 1)
    with pytest.raises(InvalidParameterError, match=r"^points must be an array of numbers"):
        knn_csr([["a"]], 1)
    nbr, dist = knn_query(pts, 3)
    bad = nbr.copy()
    bad[4, 1] = 10
    with pytest.raises(InvalidParameterError, match=r"nbr must hold node ids in \[0, 9\]; got 10"):
        symmetric_csr(bad, dist)
    bad[4, 1] = 4
    with pytest.raises(InvalidParameterError, match=r"nbr must not hold self loops; node 4"):
        symmetric_csr(bad, dist)
    with pytest.raises(InvalidParameterError, match=r"dist must have the shape of nbr, \(10, 3\)"):
        symmetric_csr(nbr, dist[:, :2])


def test_recipe_helpers_refuse_degenerate_inputs():
    # Before: NaN scales (sigma = 0), scales growing towards the ends (sigma < 0), and negative or
    # garbage counts (-9223372036854775807) from zero, negative or NaN scales.
    with pytest.raises(
        InvalidParameterError, match=r"'sigma' parameter of waypoint_scales .* Got 0"
    ):
        waypoint_scales(5, 0.0)
    with pytest.raises(InvalidParameterError, match=r"'sigma' parameter of waypoint_scales"):
        waypoint_scales(5, -1.0)
    with pytest.raises(InvalidParameterError, match=r"'n_waypoints' parameter of waypoint_scales"):
        waypoint_scales(-2, 1.0)
    with pytest.raises(InvalidParameterError, match=r"'n_waypoints' parameter of default_sigma"):
        default_sigma(1)  # sigma would be 0
    with pytest.raises(InvalidParameterError, match=r"'n_samples' parameter of waypoint_counts"):
        waypoint_counts(-5, np.ones(3))
    with pytest.raises(InvalidParameterError, match=r"'n_samples' parameter of waypoint_counts"):
        waypoint_counts(2.5, np.ones(3))
    for scales in (np.zeros(3), np.array([1.0, -1.0, 1.0]), np.array([1.0, np.nan]), "abc"):
        with pytest.raises(
            InvalidParameterError,
            match=r"^scales must be (a 1-D array of finite|an array of numbers)",
        ):
            waypoint_counts(5, scales)
    assert waypoint_counts(0, np.ones(3)).tolist() == [0, 0, 0]


def test_edge_lengths_and_objective_check_their_inputs():
    rm = sample_roadmap(*ARGS, n_nodes=60, k=4, rng=np.random.default_rng(0))
    with pytest.raises(InvalidParameterError, match=r"'chunk' parameter of edge_lengths .* Got 0"):
        edge_lengths(rm.graph, chunk=0)
    with pytest.raises(InvalidParameterError, match=r"edge_lengths needs a hioc.Graph; got str"):
        edge_lengths("graph")
    demo = np.zeros((3, 2))
    with pytest.raises(InvalidParameterError, match=r"^positions must be an array of numbers"):
        projection_objective("x", [0, 1], demo)
    with pytest.raises(InvalidParameterError, match=r"^positions must have shape \(N, D\)"):
        projection_objective(np.zeros(5), [0, 1], demo)
    # Before: an IndexError, and float node ids silently truncated.
    with pytest.raises(
        InvalidParameterError,
        match=r"^nodes must be node ids in \[0, 59\] \(rows of positions\); got 60",
    ):
        projection_objective(rm.positions, [0, 60], demo)
    with pytest.raises(InvalidParameterError, match=r"^nodes must be an array of ints"):
        projection_objective(rm.positions, [0.5, 1.7], demo)
    # Before: NaN.
    with pytest.raises(InvalidParameterError, match=r"'gamma' parameter of projection_objective"):
        projection_objective(rm.positions, [0, 1], demo, gamma=float("nan"))
    nodes = project_demonstration(rm, demo + 0.5).nodes
    assert projection_objective(rm.positions, nodes.tolist(), demo + 0.5) >= 0.0


def test_roadmap_record_checks_its_fields():
    import dataclasses

    rm = sample_roadmap(*ARGS, n_nodes=60, k=4, rng=np.random.default_rng(0))
    # Before: 1.5 and True were stored as node ids; equal start and goal passed.
    for node in (1.5, True):
        with pytest.raises(InvalidParameterError, match=r"Roadmap.start_node must be an int node"):
            dataclasses.replace(rm, start_node=node)
    with pytest.raises(InvalidParameterError, match=r"Roadmap.goal_node must be a node id in"):
        dataclasses.replace(rm, goal_node=60)
    with pytest.raises(InvalidParameterError, match=r"start_node and goal_node are the same node"):
        dataclasses.replace(rm, start_node=rm.goal_node)
    # Before: AttributeErrors.
    with pytest.raises(InvalidParameterError, match=r"Roadmap.graph must be a hioc.Graph with"):
        dataclasses.replace(rm, graph="graph")
    with pytest.raises(InvalidParameterError, match=r"Roadmap.waypoint_index must have shape \(60"):
        dataclasses.replace(rm, waypoint_index=[0, 1])
    with pytest.raises(InvalidParameterError, match=r"Roadmap.scales must have shape \(1,\)"):
        dataclasses.replace(rm, waypoints=[[0.0, 0.0]])  # one waypoint, 21 scales


def test_knn_query_refuses_coordinates_whose_distances_overflow():
    # Before: with 1e300 coordinates the squared distances overflowed and the tree returned
    # neighbour id N (and inf distances) for every point.
    pts = np.random.default_rng(0).random((10, 2)) * 1e300
    for fn in (knn_query, knn_csr):
        with pytest.raises(InvalidParameterError, match=r"^points spread over 9.*overflow"):
            fn(pts, 3)
    # A far-away but compact cloud is fine: only the spread matters.
    nbr, dist = knn_query(1e100 + np.random.default_rng(1).random((10, 2)) * 1e90, 3)
    assert nbr.max() < 10 and np.all(np.isfinite(dist))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda nb, d: d.__setitem__((2, 1), np.nan), r"dist\[2, 1\] = nan"),
        (lambda nb, d: d.__setitem__((3, 0), -1.0), r"dist\[3, 0\] = -1\.0"),
        (lambda nb, d: d.__setitem__((3, 0), np.inf), r"finite, non-negative lengths"),
        (lambda nb, d: nb.__setitem__((5, 2), nb[5, 0]), r"node 5 lists node \d twice"),
    ],
)
def test_symmetric_csr_refuses_bad_lengths_and_repeated_neighbours(edit, match):
    nbr, dist = knn_query(np.random.default_rng(0).random((10, 2)), 3)
    nbr, dist = nbr.copy(), dist.copy()
    edit(nbr, dist)
    with pytest.raises(InvalidParameterError, match=match):
        symmetric_csr(nbr, dist)


def test_sample_roadmap_refuses_requests_beyond_the_machines_memory():
    import psutil

    with pytest.raises(
        InvalidParameterError, match=r"n_nodes = 1,000,000,000: .* needs about [\d,.]+ GiB"
    ):
        sample_roadmap(*ARGS, n_nodes=10**9, k=15, rng=np.random.default_rng(0))
    # The estimate grows linearly and stays below the machine for the paper's 210,000 nodes.
    from hioc.roadmap import roadmap_bytes

    assert roadmap_bytes(210_000, 15, 7) < psutil.virtual_memory().total
    assert roadmap_bytes(2 * 10**5, 15, 7) == pytest.approx(2 * roadmap_bytes(10**5, 15, 7))
    with pytest.raises(InvalidParameterError, match=r"'progress' parameter of sample_roadmap"):
        sample_roadmap(*ARGS, n_nodes=50, k=4, rng=np.random.default_rng(0), progress="yes")


def test_the_roadmap_memory_estimate_bounds_the_measured_peak():
    """roadmap_bytes is an upper estimate of what a build really allocates (numpy's tracer)."""
    import tracemalloc

    from hioc.roadmap import roadmap_bytes

    lower, upper = -np.pi * np.ones(7), np.pi * np.ones(7)
    start, goal = -np.ones(7), np.ones(7)
    tracemalloc.start()
    sample_roadmap(start, goal, lower, upper, n_nodes=20_000, k=15, rng=np.random.default_rng(0))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < roadmap_bytes(20_000, 15, 7) < 4 * peak
