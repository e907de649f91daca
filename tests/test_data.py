"""The data records: Trajectory, Demonstration, and DecisionArrays against per-decision references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hioc
from hioc import Decision, DecisionArrays, Trajectory, decisions_from_path
from hioc.errors import InvalidDemonstrationError, NoPathError
from hioc.value_features import AngleHistory, RevisitedIntersection, RevisitedSegment

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------------------------- Trajectory
def test_trajectory_stores_validated_read_only_arrays_and_interpolates():
    traj = Trajectory([0.0, 1.0, 3.0], [[0.0, 0.0], [1.0, 2.0], [3.0, 2.0]], scene="room", name="a")
    assert (traj.n_samples, traj.n_dims, traj.duration, traj.scene) == (3, 2, 3.0, "room")
    np.testing.assert_allclose(traj.at([0.5, 2.0, -1.0, 9.0]), [[0.5, 1], [2, 2], [0, 0], [3, 2]])
    with pytest.raises(ValueError):
        traj.configurations[0, 0] = 5.0
    assert Trajectory(np.arange(4.0), np.arange(4.0)).n_dims == 1  # (T,) is n = 1


@pytest.mark.parametrize(
    ("times", "q", "match"),
    [
        ([0.0, 1.0, 1.0], np.zeros((3, 2)), "strictly increasing; sample 2"),
        ([0.0, 2.0, 1.0], np.zeros((3, 2)), "strictly increasing"),
        ([0.0, np.nan], np.zeros((2, 2)), "must be finite; sample 1"),
        ([], np.zeros((0, 2)), "non-empty 1-D"),
        ([[0.0, 1.0]], np.zeros((2, 2)), "non-empty 1-D"),
        ([0.0, 1.0], np.zeros((3, 2)), r"shape \(T, n\) with T = 2"),
        ([0.0, 1.0], [[0.0, 1.0], [np.inf, 0.0]], "row 1"),
        (["a", "b"], np.zeros((2, 2)), "array of numbers"),
    ],
)
def test_trajectory_refuses_bad_samples(times, q, match):
    with pytest.raises(InvalidDemonstrationError, match=match):
        Trajectory(times, q)


def test_demonstration_arrays_are_read_only():
    g = hioc.Graph.from_edges(3, [0, 1], [1, 2], np.ones((2, 1)))
    demo = hioc.Demonstration(g, np.array([0, 1, 2]))
    for arr in (demo.nodes, demo.edges):
        with pytest.raises(ValueError):
            arr[0] = 10**9


# ------------------------------------------------------------------------------ DecisionArrays
def _walks(seed: int, n: int = 4):
    """Random walks (with revisits) on a small grid, each ending at its own goal."""
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(2, 5)), int(rng.integers(2, 5))
    g = hioc.Graph.from_grid((h, w), rng.uniform(0.1, 1, (h, w, 2)))
    paths = []
    for _ in range(n):
        path = [int(rng.integers(g.n_nodes))]
        for _ in range(int(rng.integers(1, 12))):
            path.append(int(rng.choice(g.successors(path[-1]))))
        goal = path[-1]
        first = path.index(goal)  # cut at the first arrival (the goal is absorbing)
        path = path[: first + 1]
        if len(path) >= 2:
            paths.append(np.asarray(path))
    return g, paths


@SETTINGS
@given(st.integers(0, 10_000))
def test_from_paths_equals_decisions_from_path_path_by_path(seed):
    g, paths = _walks(seed)
    if not paths:
        return
    arrays = DecisionArrays.from_paths(g, paths)
    reference = [d for p in paths for d in decisions_from_path(g, p)]
    assert arrays.n_decisions == len(reference)
    for i, (got, ref) in enumerate(zip(arrays.decisions, reference, strict=True)):
        assert (got.node, got.goal, got.chosen) == (ref.node, ref.goal, ref.chosen), i
        assert [a.tolist() for a in got.actions] == [a.tolist() for a in ref.actions]
        np.testing.assert_array_equal(got.history, ref.history)
    np.testing.assert_array_equal(
        arrays.chosen_edge, np.concatenate([g.edge_ids(p[:-1], p[1:]) for p in paths])
    )
    # Flattening the Decision records gives the same arrays.
    again = DecisionArrays.from_decisions([decisions_from_path(g, p) for p in paths])
    for name in ("node", "goal", "chosen", "trajectory", "offsets", "edges", "ends"):
        np.testing.assert_array_equal(getattr(again, name), getattr(arrays, name), err_msg=name)


@SETTINGS
@given(st.integers(0, 10_000))
def test_vectorised_value_features_equal_a_per_decision_reference(seed):
    """transform on the flat arrays = the features written out per decision (sets, loops)."""
    g, paths = _walks(seed)
    if not paths:
        return
    arrays = DecisionArrays.from_paths(g, paths)
    rng = np.random.default_rng(seed)
    seg = rng.integers(0, 3, g.n_nodes)  # a node -> segment map with collisions
    inter = rng.integers(0, 4, g.n_nodes)
    cols = {
        "edges": RevisitedSegment().transform(arrays)[:, 0],
        "nodes": RevisitedSegment("nodes").transform(arrays)[:, 0],
        "map": RevisitedSegment(seg).transform(arrays)[:, 0],
        "identity": RevisitedIntersection().transform(arrays)[:, 0],
        "inter": RevisitedIntersection(inter).transform(arrays)[:, 0],
    }
    expected: dict[str, list[float]] = {k: [] for k in cols}
    for dec in arrays.decisions:
        h = dec.history.tolist()
        driven = {(h[j], h[j + 1]) for j in range(len(h) - 1)}
        for a in dec.actions:
            heads = g.heads[a].tolist()
            steps = list(zip(g.tails[a].tolist(), heads, strict=True))
            expected["edges"].append(float(any(s in driven for s in steps)))
            expected["nodes"].append(float(any(v in h for v in heads)))
            expected["map"].append(float(any(seg[v] in set(seg[h]) for v in heads)))
            expected["identity"].append(float(heads[-1] in h))
            expected["inter"].append(float(inter[heads[-1]] in set(inter[h])))
    for k, col in cols.items():
        np.testing.assert_array_equal(col, expected[k], err_msg=k)
    # The per-decision call is the same implementation on one decision.
    for i, dec in enumerate(arrays.decisions[:5]):
        lo, hi = arrays.offsets[i], arrays.offsets[i + 1]
        np.testing.assert_array_equal(RevisitedSegment(seg)(dec)[:, 0], cols["map"][lo:hi])


def test_multi_edge_actions_and_the_default_transform():
    """Actions that are edge paths (AngleHistory's vectorised transform: the end of each)."""
    g = hioc.Graph.from_grid((3, 3), np.ones((3, 3, 1)))
    e = g.edge_ids([0, 1, 0, 3], [1, 2, 3, 4])
    dec = Decision(g, 8, 0, (np.array([e[0], e[1]]), np.array([e[2], e[3]])), 1, np.array([1, 0]))
    arrays = DecisionArrays.from_decisions([[dec]])
    np.testing.assert_array_equal(arrays.ends, [2, 4])
    np.testing.assert_array_equal(RevisitedSegment("nodes").transform(arrays)[:, 0], [1.0, 0.0])
    np.testing.assert_array_equal(RevisitedSegment().transform(arrays)[:, 0], [0.0, 0.0])
    vf = AngleHistory(1)
    np.testing.assert_array_equal(vf.transform(arrays), vf(dec))


def test_subset_keeps_labels_and_histories_and_on_graph_swaps_features():
    g, paths = _walks(3, n=6)
    arrays = DecisionArrays.from_paths(g, paths)
    keep = np.arange(arrays.n_decisions) % 2 == 0
    sub = arrays.subset(keep)
    np.testing.assert_array_equal(sub.trajectory, arrays.trajectory[keep])
    for got, ref in zip(
        sub.decisions, [d for d, k in zip(arrays.decisions, keep, strict=True) if k], strict=True
    ):
        np.testing.assert_array_equal(got.history, ref.history)
        assert got.chosen == ref.chosen and [a.tolist() for a in got.actions] == [
            a.tolist() for a in ref.actions
        ]
    other = g.with_features(np.full((g.n_edges, 3), 2.0))
    moved = sub.on_graph(other)
    assert moved.graphs[0] is other and moved.graphs[0].n_features == 3
    line = hioc.Graph.from_edges(2, [0], [1], np.ones((1, 1)))
    with pytest.raises(InvalidDemonstrationError, match="same nodes and edges"):
        sub.on_graph(line)
    with pytest.raises(InvalidDemonstrationError, match="keeps no decisions"):
        arrays.subset(np.zeros(arrays.n_decisions, bool))


FIELDS = (
    "graph_index goal node chosen trajectory offsets edge_offsets edges history history_start "
    "history_stop"
).split()


def _same_record(derived, graphs, info=None):
    """``derived`` (built unchecked) equals the record the checking constructor builds."""
    checked = DecisionArrays(graphs, **{f: getattr(derived, f) for f in FIELDS}, info=info)
    for f in (*FIELDS, "ends"):
        a = getattr(derived, f)
        assert a.dtype == np.int64 and not a.flags.writeable, f
        np.testing.assert_array_equal(a, getattr(checked, f), err_msg=f)
    assert derived.graphs == checked.graphs and derived.info == checked.info


def test_records_derived_from_checked_ones_equal_checked_records():
    # from_paths, subset (by mask), on_graph and from_walks skip the field checks: their records
    # equal what the checking constructor makes of the same fields.
    g, paths = _walks(4, n=8)
    assert len(paths) >= 3 and g.n_nodes >= 4
    arrays = DecisionArrays.from_paths(g, paths)
    _same_record(arrays, (g,))
    keep = np.arange(arrays.n_decisions) % 3 != 1
    _same_record(arrays.subset(keep), (g,))
    other = g.with_features(np.full((g.n_edges, 2), 3.0))
    _same_record(arrays.on_graph(other), (other,))
    walks = [paths[0][:2], paths[1][:1], paths[2]]
    ends = [int(w[-1]) for w in walks]
    goal = next(v for v in range(g.n_nodes) if v not in ends)
    lo, hi = g.indptr[ends], g.indptr[np.add(ends, 1)]
    edges = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi, strict=True)])
    offsets = np.concatenate([[0], np.cumsum(hi - lo)])
    walk_arrays = DecisionArrays.from_walks(g, goal, walks, offsets, edges)
    _same_record(walk_arrays, (g,))
    np.testing.assert_array_equal(walk_arrays.node, [w[-1] for w in walks])
    assert [h.tolist() for h in walk_arrays.histories()] == [list(w) for w in walks]
    # Decision indices in any order are checked as before.
    t = arrays.trajectory
    long = int(np.flatnonzero(np.bincount(t) >= 2)[0])
    a, b = np.flatnonzero(t == long)[:2]
    c = int(np.flatnonzero(t != long)[0])
    with pytest.raises(InvalidDemonstrationError, match="must be consecutive"):
        arrays.subset(np.array([a, c, b]))


def test_decision_arrays_refuse_inconsistent_arrays():
    g = hioc.Graph.from_edges(3, [0, 1, 0], [1, 2, 2], np.ones((3, 1)))
    good = DecisionArrays.from_paths(g, [np.array([0, 1, 2])])
    fields = {f: getattr(good, f) for f in (
        "graphs graph_index goal node chosen trajectory offsets edge_offsets edges history "
        "history_start history_stop").split()}  # fmt: skip

    def with_(**kw):
        return DecisionArrays(**{**fields, **kw})

    with pytest.raises(InvalidDemonstrationError, match="not in its action set"):
        with_(chosen=np.array([5, 0]))
    with pytest.raises(InvalidDemonstrationError, match="not from the current node"):
        with_(node=np.array([1, 0]), history=np.array([1, 0, 2]))
    with pytest.raises(InvalidDemonstrationError, match="history of decision 0 ends at node"):
        with_(history_stop=np.array([2, 2]))
    with pytest.raises(InvalidDemonstrationError, match="must be consecutive"):
        DecisionArrays.from_paths(g, [np.array([0, 1])] * 3, trajectory=np.array([0, 1, 0]))
    with pytest.raises(InvalidDemonstrationError, match="stands at its goal"):
        with_(goal=np.array([0, 2]))
    with pytest.raises(InvalidDemonstrationError, match="1-D integer array"):
        with_(edges=np.array([0.5, 1.0, 2.0]))
    with pytest.raises(NoPathError, match="cannot be reached from node 1"):
        DecisionArrays.from_paths(hioc.Graph.from_edges(3, [0, 0], [1, 2], np.ones((2, 1))),
                                  [np.array([0, 1])], [2])  # fmt: skip
    with pytest.raises(InvalidDemonstrationError, match="passes through its goal"):
        DecisionArrays.from_paths(g, [np.array([0, 1, 2])], [1])
