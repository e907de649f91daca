"""Graph construction, validation and feature bookkeeping."""

from __future__ import annotations

import itertools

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
    assert g.n_nodes == 3 and g.n_edges == 4 and g.node_labels == ("a", "b", "c")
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
    with pytest.raises(
        hioc.InvalidGraphError, match=r"one row per edge: expected 2 rows; got shape \(3, 1\)"
    ):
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
    with pytest.raises(
        hioc.InvalidParameterError,
        match="The 'connectivity' parameter of Graph.from_grid must be one of 4, 8. Got 6",
    ):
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


def test_a_validated_graph_is_immutable():
    """Issue 10, item 1: writing into a graph's arrays raises instead of crashing a kernel later."""
    g = hioc.Graph.from_grid((4, 4), np.ones((4, 4, 1)), connectivity=4)
    with pytest.raises(ValueError, match="read-only"):
        g.indptr[5] = 10**7
    costs = np.full(g.n_edges, 2.0)
    hioc.soft_cost_to_go(g, costs, 15, horizon=5)  # the graph is intact: the solve still runs
    with pytest.raises(ValueError, match="read-only"):
        g.heads[3] = 10**6
    paths = hioc.sample_paths(g, costs, 15, 0, 5, np.random.default_rng(0))
    assert all(int(np.max(p)) < g.n_nodes for p in paths)
    rev_indptr, rev_edges, rev_tails = g.reverse
    arrays = [g.indptr, g.heads, g.tails, g.out_degree, g.edge_features, g.positions, g._keys]
    arrays += [rev_indptr, rev_edges, rev_tails, g.strong_components, g.reaching(15)]
    assert not any(a.flags.writeable for a in arrays)
    with pytest.raises(AttributeError, match="immutable"):
        g.indptr = np.zeros(17, dtype=np.int64)
    # The adjacency matrices are the caller's own: changing one leaves the graph alone.
    adj = g.adjacency()
    adj.indices[:] = 0
    assert g.heads[0] == 1


def test_a_graph_copies_the_arrays_its_caller_can_still_write(tmp_path):
    indptr = np.array([0, 1, 2, 2], dtype=np.int64)
    heads = np.array([1, 2], dtype=np.int32)
    feats = np.ones((2, 1))
    pos = np.zeros((3, 2))
    g = hioc.Graph(indptr, heads, edge_features=feats, positions=pos)
    indptr[1], heads[0], feats[0, 0], pos[0, 0] = 2, 0, np.nan, np.inf
    assert g.indptr.tolist() == [0, 1, 2, 2] and g.heads.tolist() == [1, 2]
    assert np.all(np.isfinite(g.edge_features)) and np.all(np.isfinite(g.positions))
    # A read-only view of a writable array is copied too; a frozen graph's arrays are shared.
    view = heads.copy()
    ro = view[:]
    ro.flags.writeable = False
    g2 = hioc.Graph(g.indptr, ro, edge_features=g.edge_features)
    assert not np.shares_memory(g2.heads, view)
    # A read-only memory map of a file is shared (nobody can write through it); a copy-on-write
    # one ("c", writable) is copied.
    np.save(tmp_path / "heads.npy", heads)
    mapped = np.load(tmp_path / "heads.npy", mmap_mode="r")
    assert np.shares_memory(
        hioc.Graph(g.indptr, mapped, edge_features=np.ones((2, 1))).heads, mapped
    )
    cow = np.load(tmp_path / "heads.npy", mmap_mode="c")
    assert not np.shares_memory(hioc.Graph(g.indptr, cow, edge_features=np.ones((2, 1))).heads, cow)
    g3 = g.with_features(np.full((2, 1), 3.0))
    assert np.shares_memory(g3.heads, g.heads) and np.shares_memory(g3.indptr, g.indptr)
    # Sparse node features are copied (and made canonical) as well.
    nf = sp.csr_matrix(np.array([[1.0], [2.0], [3.0]]))
    gs = hioc.Graph.from_edges(3, [0, 1], [1, 2], node_features=nf)
    nf.data[:] = np.nan
    np.testing.assert_array_equal(gs.edge_costs([1.0]), [2.0, 3.0])
    with pytest.raises(ValueError, match="read-only"):
        gs.node_features.data[0] = 5.0


def test_a_pickled_graph_stays_read_only():
    import pickle

    g = hioc.Graph.from_edges(3, [0, 1], [1, 2], np.ones((2, 1)))
    _ = g.tails  # a cached array travels too
    g2 = pickle.loads(pickle.dumps(g))
    assert not g2.heads.flags.writeable and not g2.tails.flags.writeable
    np.testing.assert_array_equal(g2.heads, g.heads)


@pytest.mark.parametrize(
    ("shape", "cells", "kwargs", "match"),
    [
        (
            (4, 3),
            np.arange(24.0).reshape(3, 4, 2),
            {},
            r"cell_features must have shape \(4, 3, d\)",
        ),
        ((1, 1), np.ones((3, 4, 2)), {}, r"cell_features must have shape \(1, 1, d\)"),
        ((4, 4), np.ones((16, 1)), {}, r"cell_features must have shape \(4, 4, d\)"),
        ((4, 4), np.ones((4, 4)), {}, r"cell_features must have shape \(4, 4, d\)"),
        ((4, 4), np.ones((4, 4, 0)), {}, r"with d >= 1"),
        ((True, 4), np.ones((1, 4, 1)), {}, "The 'shape' parameter of Graph.from_grid"),
        ((4,), np.ones((4, 1, 1)), {}, "The 'shape' parameter of Graph.from_grid"),
        ((4, 4.0), np.ones((4, 4, 1)), {}, "The 'shape' parameter of Graph.from_grid"),
        ((0, 4), np.ones((0, 4, 1)), {}, "The 'shape' parameter of Graph.from_grid"),
        ((4, 4), np.ones((4, 4, 1)), {"connectivity": 4.0}, "'connectivity' parameter.*Got 4.0"),
        ((4, 4), np.ones((4, 4, 1)), {"connectivity": True}, "'connectivity' parameter"),
        ((4, 4), np.ones((4, 4, 1)), {"scale_by_length": "no"}, "'scale_by_length' parameter"),
        ((4, 4), np.ones((4, 4, 1)), {"blocked": np.full((4, 4), "x")}, "blocked must be a bool"),
        ((4, 4), np.ones((4, 4, 1)), {"blocked": np.zeros((4, 4))}, "blocked must be a bool"),
        ((4, 4), np.ones((4, 4, 1)), {"blocked": "none"}, "blocked must be a bool"),
        ((4, 4), np.ones((4, 4, 1)), {"blocked": np.zeros((4, 3), bool)}, "blocked must be a bool"),
        ((2, 2), [["a", "b"], ["c", "d"]], {}, "cell_features must be an array of numbers"),
        ((2, 2), np.full((2, 2, 1), np.nan), {}, "cell_features holds NaN or inf"),
    ],
)
def test_from_grid_refuses_what_it_used_to_guess(shape, cells, kwargs, match):
    """Issue 10, item 4: no silent reshaping, no truthy stand-ins for ints, bools or masks."""
    with pytest.raises(hioc.HiocError, match=match):
        hioc.Graph.from_grid(shape, cells, **kwargs)


def test_from_grid_keeps_each_cell_its_features():
    cells = np.arange(24.0).reshape(4, 3, 2)
    g = hioc.Graph.from_grid((4, 3), cells, scale_by_length=False, connectivity=np.int64(4))
    for r in range(4):
        for c in range(3):
            np.testing.assert_array_equal(g.node_features[r * 3 + c], cells[r, c])
            np.testing.assert_array_equal(g.positions[r * 3 + c], [r, c])


def test_edgeless_graphs_build():
    """Issue 10, item 9: ``from_edges(3, [], [], np.zeros((0, 1)))`` is a graph of 3 lone nodes."""
    g = hioc.Graph.from_edges(3, [], [], np.zeros((0, 1)))
    assert g.n_nodes == 3 and g.n_edges == 0 and g.out_degree.tolist() == [0, 0, 0]
    assert g.edge_ids([0], [1]).tolist() == [-1]
    assert g.reaching(2).tolist() == [False, False, True]
    assert np.unique(g.strong_components).size == 3
    with pytest.raises(hioc.NoPathError):
        hioc.cost_to_go(g, np.zeros(0), 2).path(0)
    gn = hioc.Graph.from_edges(2, np.array([], dtype=int), [], node_features=np.ones((2, 1)))
    assert gn.n_edges == 0 and gn.edge_costs([1.0]).shape == (0,)


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((3, [0.0], [1.0], np.ones((1, 1))), {}, "tails must be an array of ints"),
        ((3, [True], [False], np.ones((1, 1))), {}, "tails must be an array of ints"),
        ((3, "01", [1], np.ones((1, 1))), {}, "tails must be an array of ints"),
        ((3, None, None, np.ones((1, 1))), {}, "tails must be an array of ints"),
        ((3, [0], [1], [[True]]), {}, "features must be an array of numbers"),
        ((3, [0], [1], [[1 + 1j]]), {}, "features must be an array of numbers"),
        ((3, [0], [1], [["1.5"]]), {}, "features must be an array of numbers"),
        ((3.0, [0], [1], np.ones((1, 1))), {}, "The 'n_nodes' parameter of Graph.from_edges"),
        ((True, [0], [0], np.ones((1, 1))), {}, "The 'n_nodes' parameter of Graph.from_edges"),
        ((10**12, [0], [1], np.ones((1, 1))), {}, "The 'n_nodes' parameter of Graph.from_edges"),
        ((3, [0], [1], np.ones((1, 1))), {"positions": np.ones((2, 2))}, r"positions must have"),
        ((3, [0], [1], np.ones((1, 1))), {"positions": [[np.nan]] * 3}, "positions holds NaN"),
        ((3, [0], [1], np.ones((1, 1))), {"node_labels": "abc"}, "node_labels must be a seq"),
    ],
)
def test_from_edges_refuses_malformed_input(args, kwargs, match):
    with pytest.raises(hioc.HiocError, match=match):
        hioc.Graph.from_edges(*args, **kwargs)


def test_graph_methods_refuse_malformed_input():
    g = hioc.Graph.from_edges(3, [0, 1], [1, 2], np.ones((2, 1)))
    with pytest.raises(hioc.InvalidParameterError, match="tails must be an array of int"):
        g.edge_ids([0.5], [1])
    with pytest.raises(hioc.InvalidParameterError, match="same shape"):
        g.edge_ids([0, 1], [1])
    with pytest.raises(hioc.InvalidParameterError, match="edge weights must be finite"):
        g.adjacency([1.0, np.nan])
    with pytest.raises(hioc.InvalidParameterError, match="weights must be an array of numbers"):
        g.edge_costs(["1"])
    with pytest.raises(hioc.InvalidParameterError, match="edge costs features @ weights overflow"):
        hioc.Graph.from_edges(3, [0, 1], [1, 2], np.full((2, 1), 1e300)).edge_costs([1e300])
    with pytest.raises(hioc.InvalidParameterError, match="edge_visits holds NaN"):
        g.feature_counts([np.nan, 1.0])
    with pytest.raises(hioc.InvalidParameterError, match="The 'G' parameter of Graph.from_net"):
        hioc.Graph.from_networkx({0: [1]}, ["w"])
    with pytest.raises(hioc.InvalidGraphError, match="attribute 'w' of edge .* real number"):
        hioc.Graph.from_networkx(nx.Graph([(0, 1, {"w": "heavy"})]), ["w"])
    with pytest.raises(hioc.InvalidParameterError, match="'feature_attrs' parameter"):
        hioc.Graph.from_networkx(nx.Graph([(0, 1, {"w": 1.0})]), "w")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(st.integers(0, 5), max_size=4), min_size=1, max_size=6))
def test_row_order_check_agrees_with_a_row_by_row_reading(rows):
    # Any CSR with heads in range: accepted exactly when every row's heads strictly increase; a
    # row with a repeated head and no descent is a parallel edge, any descent an unsorted row.
    indptr = np.concatenate([[0], np.cumsum([len(r) for r in rows])])
    heads = np.array([h for r in rows for h in r], dtype=np.int64)
    n = max(len(rows), 6)
    indptr = np.concatenate([indptr, np.full(n + 1 - indptr.size, indptr[-1])])
    descent = any(a > b for r in rows for a, b in itertools.pairwise(r))
    repeat = any(a == b for r in rows for a, b in itertools.pairwise(r))
    feats = np.ones((heads.size, 1))
    if descent:
        with pytest.raises(hioc.InvalidGraphError, match="sorted increasingly"):
            hioc.Graph(indptr, heads, edge_features=feats)
    elif repeat:
        with pytest.raises(hioc.InvalidGraphError, match="parallel edges"):
            hioc.Graph(indptr, heads, edge_features=feats)
    else:
        graph = hioc.Graph(indptr, heads, edge_features=feats)
        assert graph.n_edges == heads.size


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.lists(st.integers(-2, 7), max_size=4), min_size=1, max_size=6),
    st.integers(0, 3),
    st.sampled_from([np.int32, np.int64]),
)
def test_one_pass_csr_check_agrees_with_a_row_by_row_reading(rows, bump, dtype):
    # rows_well_formed (the compiled check Graph runs) against a plain reading of the same arrays:
    # heads in 0..n-1 and strictly increasing per row, indptr from 0 to E without decreasing
    # (``bump`` breaks indptr: 1 a decrease, 2 a wrong end, 3 a wrong start). Where it says no,
    # Graph raises the error that names the fault.
    from hioc._graph_arrays import rows_well_formed

    n = 6
    rows = rows[:n] + [[]] * (n - len(rows[:n]))
    indptr = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64)
    heads = np.array([h for r in rows for h in r], dtype=dtype)
    if bump == 1 and indptr[-1] > 0:
        indptr[1:-1] = indptr[-1]  # rows 0..n-2 own every edge ...
        indptr[1] = indptr[-1] + 1  # ... and the first row pointer overshoots: a decrease after
    elif bump == 2:
        indptr[-1] += 1
    elif bump == 3:
        indptr[0] = 1
    ordered = bool(np.all(np.diff(indptr) >= 0)) and indptr[0] == 0 and indptr[-1] == heads.size
    valid = ordered and all(
        0 <= heads[e] < n and (e == indptr[s] or heads[e - 1] < heads[e])
        for s in range(n)
        for e in range(indptr[s], indptr[s + 1])
    )

    def read_only(a):  # as Graph hands them over
        return np.frombuffer(a.tobytes(), a.dtype)

    assert rows_well_formed(read_only(indptr), read_only(heads.astype(np.int32)), n) == valid
    feats = np.ones((heads.size, 1))
    if valid:
        assert hioc.Graph(indptr, heads, edge_features=feats).n_edges == heads.size
    else:
        with pytest.raises(hioc.InvalidGraphError, match="indptr must|outside 0|sorted|parallel"):
            hioc.Graph(indptr, heads, edge_features=feats)
