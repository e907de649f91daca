"""Graph construction, validation and feature bookkeeping."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import hioc


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 12))
def test_from_edges_sorts_and_keeps_features_with_their_edges(seed, n):
    rng = np.random.default_rng(seed)
    pairs = {(int(a), int(b)) for a, b in rng.integers(0, n, (3 * n, 2))}
    tails, heads = (
        np.array(x) for x in zip(*sorted(pairs, key=lambda _: rng.random()), strict=True)
    )
    feats = rng.normal(size=(tails.size, 3))
    g = hioc.Graph.from_edges(n, tails, heads, feats)
    ids = g.edge_ids(tails, heads)
    assert np.all(ids >= 0) and np.unique(ids).size == tails.size
    np.testing.assert_array_equal(g.tails[ids], tails)
    np.testing.assert_array_equal(g.heads[ids], heads)
    np.testing.assert_array_equal(g.edge_features[ids], feats)
    assert g.edge_ids([0, -1, n], [n, 0, 0]).tolist() == [-1, -1, -1]  # ids out of range: no edge
    rev_indptr, rev_edges, rev_tails = g.reverse
    for v in range(n):
        into = rev_edges[rev_indptr[v] : rev_indptr[v + 1]]
        assert np.all(g.heads[into] == v)
        np.testing.assert_array_equal(rev_tails[rev_indptr[v] : rev_indptr[v + 1]], g.tails[into])


def test_grid_builder_connectivity_and_obstacles():
    blocked = np.zeros((4, 5), dtype=bool)
    blocked[1, 2] = True
    g4 = hioc.Graph.from_grid((4, 5), np.ones((4, 5, 1)), connectivity=4, blocked=blocked)
    g8 = hioc.Graph.from_grid((4, 5), np.ones((4, 5, 1)), connectivity=8, blocked=blocked)
    # Blocked cells have no edges in or out.
    for g in (g4, g8):
        assert g.out_degree[7] == 0 and np.all(g.heads != 7)
    # An interior free cell has 4 / 8 neighbours; corner (0, 0) has 2 / 3.
    assert g4.out_degree[0] == 2 and g8.out_degree[0] == 3
    assert g4.out_degree[2 * 5 + 1] == 4 and g8.out_degree[2 * 5 + 1] == 7  # (1, 2) is blocked
    diag = g8.edge_ids([0], [6])[0]
    assert g8.edge_features[diag, 0] == pytest.approx(np.sqrt(2))
    np.testing.assert_array_equal(g8.positions[13], [2.0, 3.0])


def test_node_features_cost_entering_a_node_and_may_be_sparse():
    nf = sp.csr_matrix(np.array([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0]]))
    g = hioc.Graph.from_edges(3, [0, 1, 2], [1, 2, 0], node_features=nf)
    np.testing.assert_allclose(g.edge_costs([1.0, 1.0]), [2.0, 3.0, 1.0])
    # Feature counts of traversing every edge once: the features of every head once.
    np.testing.assert_allclose(g.feature_counts(np.ones(3)), [4.0, 2.0])


def test_from_networkx_round_trip():
    G = nx.Graph()
    G.add_edge("a", "b", length=2.0)
    G.add_edge("b", "c", length=3.0)
    g = hioc.Graph.from_networkx(G, ["length"])
    assert g.n_nodes == 3 and g.n_edges == 4 and g.node_labels == ["a", "b", "c"]
    e = g.edge_ids([2], [1])[0]
    assert g.edge_features[e, 0] == 3.0
    D = nx.DiGraph()
    D.add_node(0, speed=1.0)
    D.add_node(1, speed=2.0)
    D.add_edge(0, 1)
    gd = hioc.Graph.from_networkx(D, node_feature_attrs=["speed"])
    assert gd.feature_kind == "node" and gd.n_edges == 1


def test_invalid_graphs_raise_typed_errors():
    with pytest.raises(hioc.InvalidGraphError, match="node id 5, outside 0..2"):
        hioc.Graph.from_edges(3, [0, 1], [1, 5], np.ones((2, 1)))
    with pytest.raises(hioc.InvalidGraphError, match="one row per edge: expected 2 rows, got 3"):
        hioc.Graph.from_edges(3, [0, 1], [1, 2], np.ones((3, 1)))
    with pytest.raises(hioc.InvalidGraphError, match="non-finite"):
        hioc.Graph.from_edges(3, [0, 1], [1, 2], np.array([[1.0], [np.nan]]))
    with pytest.raises(hioc.InvalidGraphError, match="parallel edges are not supported"):
        hioc.Graph.from_edges(3, [0, 0], [1, 1], np.ones((2, 1)))
    with pytest.raises(hioc.InvalidGraphError, match="exactly one of edge_features"):
        hioc.Graph.from_edges(3, [0], [1])
    with pytest.raises(hioc.InvalidGraphError, match=r"node_features must have shape \(3, d\)"):
        hioc.Graph.from_edges(3, [0], [1], node_features=np.ones((2, 1)))
    with pytest.raises(hioc.InvalidGraphError, match="sorted increasingly within each row"):
        hioc.Graph(np.array([0, 2, 2, 2]), np.array([2, 1]), edge_features=np.ones((2, 1)))
    with pytest.raises(hioc.InvalidGraphError, match="multigraphs"):
        hioc.Graph.from_networkx(nx.MultiGraph([(0, 1)]), ["w"])
    with pytest.raises(hioc.InvalidGraphError, match="has no attribute 'w'"):
        hioc.Graph.from_networkx(nx.Graph([(0, 1)]), ["w"])
    with pytest.raises(hioc.InvalidParameterError, match="connectivity must be 4 or 8"):
        hioc.Graph.from_grid((3, 3), np.ones((3, 3, 1)), connectivity=6)
    g = hioc.Graph.from_edges(3, [0, 1], [1, 2], np.ones((2, 2)))
    with pytest.raises(hioc.InvalidParameterError, match=r"shape \(2,\) to match the graph's 2"):
        g.edge_costs([1.0])
    with pytest.raises(hioc.InvalidDemonstrationError, match="not a node of the graph"):
        hioc.Demonstration(g, [0, 7])
    with pytest.raises(hioc.InvalidDemonstrationError, match="at least 2 nodes"):
        hioc.Demonstration(g, [0])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 15))
def test_graph_layer_agrees_with_networkx(seed, n):
    """adjacency, reverse_adjacency, strong components and reachability equal networkx's answers."""
    rng = np.random.default_rng(seed)
    pairs = {(int(a), int(b)) for a, b in rng.integers(0, n, (2 * n, 2)) if a != b} | {(0, 1)}
    tails, heads = (np.array(x, dtype=int) for x in zip(*sorted(pairs), strict=True))
    g = hioc.Graph.from_edges(n, tails, heads, np.ones((tails.size, 1)))
    ref = nx.DiGraph()
    ref.add_nodes_from(range(n))
    ref.add_edges_from(zip(tails.tolist(), heads.tolist(), strict=True))
    w = rng.uniform(0.0, 2.0, g.n_edges)
    a, ra = g.adjacency(w), g.reverse_adjacency(w)
    for e in range(g.n_edges):
        assert a[g.tails[e], g.heads[e]] == w[e] and ra[g.heads[e], g.tails[e]] == w[e]
    assert a.nnz == ra.nnz == g.n_edges
    labels = g.strong_components
    for comp in nx.strongly_connected_components(ref):
        comp = list(comp)
        assert np.unique(labels[comp]).size == 1
        others = np.setdiff1d(np.arange(n), comp)
        assert not np.isin(labels[others], labels[comp[0]]).any()
    goal = int(rng.integers(n))
    expected = np.zeros(n, dtype=bool)
    expected[list(nx.ancestors(ref, goal) | {goal})] = True
    np.testing.assert_array_equal(g.reaching(goal), expected)
    forward = np.zeros(n, dtype=bool)
    forward[list(nx.descendants(ref, goal) | {goal})] = True
    np.testing.assert_array_equal(g.reachable_from(goal), forward)


def test_graph_layer_refuses_bad_nodes_and_weights():
    g = hioc.Graph.from_edges(3, [0, 1], [1, 2], np.ones((2, 1)))
    with pytest.raises(hioc.InvalidParameterError, match="goal 3 is not a node"):
        g.reaching(3)
    with pytest.raises(hioc.InvalidParameterError, match="start True is not a node"):
        g.reachable_from(True)
    with pytest.raises(hioc.InvalidParameterError, match=r"shape \(2,\), one per edge"):
        g.adjacency(np.ones(3))
