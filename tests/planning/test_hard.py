"""The bounded Dijkstra search and the union of shortest paths against the full search."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tests.conftest import small_graphs

import hioc
from hioc.errors import InvalidParameterError
from hioc.planning import cost_to_go, partial_cost_to_go, path_union

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(small_graphs(max_nodes=8), st.floats(0.0, 3.0))
def test_partial_search_is_exact_on_its_targets(case, limit):
    graph, seed = case
    rng = np.random.default_rng(seed)
    costs = rng.uniform(0.0, 2.0, graph.n_edges)
    goal = seed % graph.n_nodes
    full = cost_to_go(graph, costs, goal)
    targets = rng.integers(0, graph.n_nodes, size=3)
    part = partial_cost_to_go(graph, costs, goal, targets, limit=limit)
    # Exact on the targets, whatever the first limit was (inf only where truly unreachable).
    np.testing.assert_allclose(part.values[targets], full.values[targets])
    # Every settled node has its exact value; the rest lie beyond the limit used.
    settled = np.isfinite(part.values)
    np.testing.assert_allclose(part.values[settled], full.values[settled])
    assert np.all(full.values[~settled] >= part.limit)
    finite = np.isfinite(full.values[targets])
    assert part.needed == (full.values[targets][finite].max() if finite.any() else 0.0)
    # The successors of settled nodes lie on shortest paths: J(s) = c(s, next) + J(next).
    nodes = np.flatnonzero(settled & (part.next_node >= 0))
    edges = graph.edge_ids(nodes, part.next_node[nodes])
    np.testing.assert_allclose(
        part.values[nodes], costs[edges] + part.values[part.next_node[nodes]], atol=1e-12
    )


@SETTINGS
@given(small_graphs(max_nodes=8))
def test_path_union_push_equals_sum_along_each_path(case):
    graph, seed = case
    rng = np.random.default_rng(seed)
    costs = rng.uniform(0.1, 2.0, graph.n_edges)
    goal = seed % graph.n_nodes
    tree = cost_to_go(graph, costs, goal)
    reach = np.flatnonzero(np.isfinite(tree.values))
    query = rng.choice(reach, size=min(4, reach.size), replace=False)
    union = path_union(graph, goal, tree.next_node, query)
    mass = rng.uniform(0.5, 2.0, query.size)
    visits = np.zeros(graph.n_edges)
    union.push(np.bincount(union.index(query), weights=mass, minlength=union.size), visits)
    # Brute force: walk every query node's path and count its edges.
    expected = np.zeros(graph.n_edges)
    for node, m in zip(query, mass, strict=True):
        path = tree.path(int(node))
        np.add.at(expected, graph.edge_ids(path[:-1], path[1:]), m)
    np.testing.assert_allclose(visits, expected)
    on_paths = {int(v) for q in query for v in tree.path(int(q))} | {goal}
    np.testing.assert_array_equal(union.nodes, sorted(on_paths))  # sorted, each node once


def test_partial_search_reuses_a_prebuilt_adjacency_and_checks_its_inputs():
    graph = hioc.Graph.from_grid((5, 5), np.ones((5, 5, 1)), connectivity=4)
    costs = np.linspace(0.5, 1.5, graph.n_edges)
    adj = graph.reverse_adjacency(costs)
    a = partial_cost_to_go(graph, None, 0, np.array([24]), adjacency=adj)
    b = partial_cost_to_go(graph, costs, 0, np.array([24]))
    np.testing.assert_array_equal(a.values, b.values)
    with pytest.raises(InvalidParameterError, match="targets"):
        partial_cost_to_go(graph, costs, 0, np.array([25]))
    with pytest.raises(InvalidParameterError, match="limit"):
        partial_cost_to_go(graph, costs, 0, np.array([3]), limit=-1.0)
    with pytest.raises(InvalidParameterError, match="graph must be a hioc.Graph"):
        partial_cost_to_go(None, costs, 0, np.array([3]))


@pytest.mark.parametrize("seed", range(6))
def test_compiled_dijkstra_matches_scipy_with_ties_and_zero_costs(seed):
    """Same J to the last bit as scipy's Dijkstra; the tree and settle order are consistent with it
    even where integer costs (zeros included) make many paths tie."""
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(seed)
    n = 300
    tails = rng.integers(0, n, 1500)
    heads = rng.integers(0, n, 1500)
    keep = tails != heads
    pairs = np.unique(np.column_stack([tails[keep], heads[keep]]), axis=0)
    graph = hioc.Graph.from_edges(n, pairs[:, 0], pairs[:, 1], np.ones((len(pairs), 1)))
    costs = rng.integers(0, 4, graph.n_edges).astype(float) * (0.5 if seed % 2 else 1.0)
    goal = int(rng.integers(n))
    tree = cost_to_go(graph, costs, goal)
    ref = dijkstra(graph.reverse_adjacency(costs), directed=True, indices=goal)
    assert np.array_equal(tree.values, ref)
    has = tree.next_node >= 0
    s = np.flatnonzero(has)
    e = tree.next_edge[s]
    assert np.array_equal(graph.tails[e], s) and np.array_equal(graph.heads[e], tree.next_node[s])
    assert np.array_equal(tree.values[s], costs[e] + tree.values[tree.next_node[s]])
    assert np.array_equal(tree.depth[s], tree.depth[tree.next_node[s]] + 1)
    assert set(tree.order.tolist()) == set(np.flatnonzero(np.isfinite(ref)).tolist())
    key = np.column_stack([tree.values[tree.order], tree.depth[tree.order]])
    assert np.all(
        (np.diff(key[:, 0]) > 0) | ((np.diff(key[:, 0]) == 0) & (np.diff(key[:, 1]) >= 0))
    )
