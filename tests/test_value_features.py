"""Value features of IOHC (paper 000, Sec. 5.2 and 5.3) on hand-checked cases."""

from __future__ import annotations

import numpy as np
import pytest

import hioc
from hioc import Decision, DecisionSet, decisions_from_path
from hioc.decisions import DecisionArrays
from hioc.errors import InvalidParameterError
from hioc.value_features import (
    AngleHistory,
    FunctionValueFeatures,
    RevisitedIntersection,
    RevisitedSegment,
    StackedValueFeatures,
    ValueFeatures,
    value_features_from_config,
)


def _square():
    """Intersections 0-1-2-3 on a unit square (both directions) plus a spur 1 -> 4 -> 2."""
    tails = [0, 1, 1, 2, 2, 3, 3, 0, 1, 4]
    heads = [1, 0, 2, 1, 3, 2, 0, 3, 4, 2]
    pos = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [1.5, 0.5]], dtype=float)
    return hioc.Graph.from_edges(5, tails, heads, np.ones((10, 1)), positions=pos)


def _at(graph, path, goal):
    """The decision at the last node of ``path`` with all out-edges, taken action = first."""
    u = int(path[-1])
    lo, hi = int(graph.indptr[u]), int(graph.indptr[u + 1])
    return Decision(graph, goal, u, tuple(range(lo, hi)), 0, np.asarray(path))


def test_revisited_segment_on_intersection_graph():
    g = _square()
    # Trip 0 -> 1 -> 2 -> 1: at node 1 again, the out-edges are 1->0, 1->2, 1->4.
    dec = _at(g, [0, 1, 2, 1], goal=3)
    heads = g.heads[[a[0] for a in dec.actions]]
    f = RevisitedSegment()(dec)[:, 0]
    expected = {0: 0.0, 2: 1.0, 4: 0.0}  # 1->2 was driven; 1->0 is another direction of 0->1
    assert f.tolist() == [expected[int(h)] for h in heads]
    assert RevisitedSegment()(_at(g, [1], goal=3)).sum() == 0  # no history yet


def test_revisited_segment_and_intersection_on_segment_graph():
    """Taxi-style MDP: nodes are road segments; segments 0..3 with a node -> segment map."""
    # Segment nodes: 0 = A->B, 1 = B->C, 2 = C->B, 3 = B->D, 4 = A->B again (a duplicate node of
    # segment 0, e.g. another lane); intersections at the end of every segment.
    seg = np.array([0, 1, 2, 3, 0])
    end_at = np.array([1, 2, 1, 3, 1])  # B=1, C=2, D=3
    g = hioc.Graph.from_edges(5, [0, 1, 2, 2, 4, 4], [1, 2, 3, 1, 1, 3], np.ones((6, 1)))
    # Trip: segment 0 (A->B), 1 (B->C), 2 (C->B); now choose between 3 (B->D) and 1 (B->C).
    dec = _at(g, [0, 1, 2], goal=3)
    ends = dec.ends.tolist()
    rs = RevisitedSegment(segment_of_node=seg)(dec)[:, 0]
    ri = RevisitedIntersection(intersection_of=end_at)(dec)[:, 0]
    assert dict(zip(ends, rs.tolist(), strict=True)) == {1: 1.0, 3: 0.0}
    by_node = RevisitedSegment(segment_of_node="nodes")
    np.testing.assert_array_equal(by_node(dec)[:, 0], rs)  # here segment ids = node ids on 0..3
    again = value_features_from_config(by_node.get_config())
    np.testing.assert_array_equal(again(dec), by_node(dec))
    with pytest.raises(InvalidParameterError, match='must be None, "nodes"'):
        RevisitedSegment(segment_of_node="edges")
    assert dict(zip(ends, ri.tolist(), strict=True)) == {1: 1.0, 3: 0.0}  # C was met, D not
    with pytest.raises(InvalidParameterError, match="has 3 entries but the graph has 5 nodes"):
        RevisitedIntersection(intersection_of=np.array([0, 1, 2]))(dec)


def test_revisited_intersection_identity():
    g = _square()
    dec = _at(g, [0, 1], goal=3)  # at 1: to 0 (met), 2, 4
    f = RevisitedIntersection()(dec)[:, 0]
    assert dict(zip(dec.ends.tolist(), f.tolist(), strict=True)) == {0: 1.0, 2: 0.0, 4: 0.0}


def test_angle_history():
    g = _square()
    dec = _at(g, [3, 0, 1], goal=2)  # came 3->0 (down), 0->1 (right); at 1: to 0, 2, 4
    f = AngleHistory(3)(dec)
    by_end = dict(zip(dec.ends.tolist(), f, strict=True))
    np.testing.assert_allclose(by_end[0], [np.pi, np.pi / 2, 0.0])  # back; vs down; no lag 3
    np.testing.assert_allclose(by_end[2], [np.pi / 2, np.pi, 0.0])  # up after right; vs down
    np.testing.assert_allclose(by_end[4], [np.pi / 4, 3 * np.pi / 4, 0.0])
    np.testing.assert_allclose(AngleHistory(1, squared=True)(dec)[:, 0], f[:, 0] ** 2)
    no_pos = hioc.Graph.from_edges(2, [0, 1], [1, 0], np.ones((2, 1)))
    with pytest.raises(InvalidParameterError, match="needs node positions"):
        AngleHistory()(Decision(no_pos, 0, 1, (1,), 0))


def test_function_and_stacked_features_and_config_round_trip():
    g = _square()
    decs = decisions_from_path(g, [0, 1, 2, 3])

    def n_out(dec):
        return g.out_degree[dec.ends].astype(float)[:, None]

    fn = FunctionValueFeatures(n_out, 1)
    stack = StackedValueFeatures(fn, AngleHistory(2), RevisitedIntersection())
    assert stack.n_features == 4 and stack.names == (
        "n_out",
        "angle_lag1",
        "angle_lag2",
        "revisited_intersection",
    )
    data = DecisionSet([decs], stack)
    assert data.value_matrix.shape == (data.n_actions_total, 4)
    assert stack.get_config() is None  # a plain function cannot be saved
    saveable = StackedValueFeatures(RevisitedSegment(), AngleHistory(2, squared=True))
    again = value_features_from_config(saveable.get_config())
    for dec in decs:
        np.testing.assert_array_equal(again(dec), saveable(dec))
    with pytest.raises(InvalidParameterError, match="unknown value-feature config"):
        value_features_from_config({"name": "Nope"})
    with pytest.raises(InvalidParameterError, match="n_features must be a positive int"):
        FunctionValueFeatures(n_out, 0)
    with pytest.raises(InvalidParameterError, match="returned shape"):
        StackedValueFeatures(FunctionValueFeatures(n_out, 2))(decs[0])


def test_subclass_in_a_few_lines():
    class Diagonal(ValueFeatures):
        n_features, names = 1, ("diagonal",)

        def __call__(self, decision):
            step = decision.graph.positions[decision.ends] - decision.graph.positions[decision.node]
            return (np.abs(step).sum(axis=1) == 2).astype(float)[:, None]

    g = hioc.Graph.from_grid((3, 3), np.ones((3, 3, 1)))
    dec = decisions_from_path(g, [0, 4, 8])[0]
    f = Diagonal()(dec)[:, 0]
    assert dict(zip(dec.ends.tolist(), f.tolist(), strict=True)) == {1: 0.0, 3: 0.0, 4: 1.0}


def _random_case(rng):
    """A random graph (1-3-D positions, some self-loops) and decisions along random walks."""
    n, p = int(rng.integers(3, 20)), int(rng.integers(1, 4))
    tails = np.concatenate([rng.integers(0, n, 3 * n), np.arange(n)])
    heads = np.concatenate([rng.integers(0, n, 3 * n), (np.arange(n) + 1) % n])
    _, first = np.unique(tails * n + heads, return_index=True)
    tails, heads = tails[first], heads[first]
    grid = rng.integers(0, 4, (n, p)) * 0.15 + 0.075  # repeated coordinates, as on a grid
    pos = grid if rng.random() < 0.5 else rng.normal(size=(n, p))
    g = hioc.Graph.from_edges(n, tails, heads, np.ones((tails.size, 1)), positions=pos)
    paths = []
    for _ in range(int(rng.integers(1, 5))):
        walk = [int(rng.integers(n))]
        for _ in range(int(rng.integers(1, 9))):
            walk.append(int(rng.choice(g.heads[g.indptr[walk[-1]] : g.indptr[walk[-1] + 1]])))
        walk = walk[: walk.index(walk[-1]) + 1]  # end at the first arrival at the goal
        if len(walk) >= 2:
            paths.append(np.array(walk))
    return g, paths


def test_angle_history_transform_equals_the_per_decision_features_to_the_bit():
    # The vectorised transform against __call__ on every decision (the base class's transform):
    # equal to the last bit, with zero displacements, short histories and 1-3-D positions.
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 60:
        g, paths = _random_case(rng)
        if not paths:
            continue
        try:
            arrays = DecisionArrays.from_paths(g, paths)
        except hioc.NoPathError:
            continue
        for vf in (AngleHistory(3), AngleHistory(1, squared=True), AngleHistory(6)):
            fast = vf.transform(arrays)
            assert fast.shape == (arrays.n_actions_total, vf.n_features)
            np.testing.assert_array_equal(fast, ValueFeatures.transform(vf, arrays))
        checked += 1
