"""Malformed input to the engine raises a typed HiocError naming the argument (issue 10, items 5-7, 9)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hioc
from hioc.errors import HiocError, InvalidParameterError

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _chain(n: int = 10) -> hioc.Graph:
    return hioc.Graph.from_edges(n, np.arange(n - 1), np.arange(1, n), np.ones((n - 1, 1)))


ENGINE = {
    "cost_to_go": lambda g, c: hioc.cost_to_go(g, c, 9),
    "soft_cost_to_go": lambda g, c: hioc.soft_cost_to_go(g, c, 9),
    "soft_cost_to_go(horizon)": lambda g, c: hioc.soft_cost_to_go(g, c, 9, horizon=12),
    "soft_policy": lambda g, c: hioc.soft_policy(g, c, 9),
    "expected_edge_visits": lambda g, c: hioc.expected_edge_visits(g, c, 0, 9),
    "sample_paths": lambda g, c: hioc.sample_paths(g, c, 0, 9, 2, np.random.default_rng(0)),
    "most_likely_path": lambda g, c: hioc.most_likely_path(g, c, 0, 9),
    "path_log_probability": lambda g, c: hioc.path_log_probability(g, c, np.arange(10)),
    "partial_cost_to_go": lambda g, c: hioc.planning.partial_cost_to_go(g, c, 9, np.arange(3)),
}


@pytest.mark.parametrize("name", sorted(ENGINE))
@pytest.mark.parametrize("graph", [None, "graph", np.ones((3, 3)), object()])
def test_every_engine_function_checks_the_graph(name, graph):
    with pytest.raises(InvalidParameterError, match="graph must be a hioc.Graph"):
        ENGINE[name](graph, np.ones(9))


BAD_COSTS = {
    "dict": {i: 1.0 for i in range(9)},
    "set": {1.0, 2.0},
    "generator": (1.0 for _ in range(9)),
    "string": "111111111",
    "numeric strings": ["1"] * 9,
    "complex": np.full(9, 1 + 0j),
    "sparse": sp.csr_matrix(np.ones((1, 9))),
    "bools": [True] * 9,
    "objects": [1.0] * 8 + [None],
    "ragged": [[1.0], [1.0, 2.0]],
    "wrong length": np.ones(8),
    "nan": [1.0] * 8 + [np.nan],
    "negative": [1.0] * 8 + [-1.0],
}


@pytest.mark.parametrize("name", sorted(ENGINE))
@pytest.mark.parametrize("kind", sorted(BAD_COSTS))
def test_bad_costs_are_refused_by_name(name, kind):
    costs = BAD_COSTS[kind]
    if kind == "generator":
        costs = (1.0 for _ in range(9))  # a fresh one for every call
    with pytest.raises(InvalidParameterError, match="costs"):
        ENGINE[name](_chain(), costs)


malformed = st.one_of(
    st.none(),
    st.booleans(),
    # Integers of every size but the valid, costly counts between 10^4 and 2^32: sample_paths with
    # 10^8 walks or a horizon of 10^8 is not malformed, only minutes and gigabytes of work (one
    # draw took 500 s and 6 GB); from 2^32 on the engine's memory checks refuse them at once.
    st.integers(-(10**30), 10**4),
    st.integers(2**32, 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.complex_numbers(),
    st.text(max_size=5),
    st.binary(max_size=5),
    st.lists(st.one_of(st.floats(), st.integers(-5, 5), st.text(max_size=2)), max_size=12),
    st.dictionaries(st.integers(0, 9), st.floats(), max_size=4),
    st.builds(lambda n, v: np.full(n, v), st.integers(0, 12), st.floats(-5.0, 5.0)),
)


@SETTINGS
@given(
    name=st.sampled_from(sorted(ENGINE)),
    costs=malformed,
    goal=malformed,
)
def test_random_malformed_input_raises_only_typed_errors(name, costs, goal):
    g = _chain()
    calls = [
        lambda: ENGINE[name](g, costs),
        lambda: hioc.cost_to_go(g, np.ones(9), goal),
        lambda: hioc.soft_cost_to_go(g, np.ones(9), 9, horizon=goal),
        lambda: hioc.sample_paths(g, np.ones(9), 0, 9, goal, np.random.default_rng(0)),
        lambda: hioc.soft_policy(g, np.ones(9), 9, horizon=4, remaining=goal),
        lambda: hioc.expected_edge_visits(g, np.ones(9), goal, 9),
    ]
    for call in calls:
        try:
            out = call()
        except HiocError:
            continue
        # Accepted: then the answer is a proper one (no NaN sneaking through).
        for arr in out if isinstance(out, list) else [getattr(out, "values", out)]:
            assert not np.any(np.isnan(np.asarray(arr, dtype=float)))


@pytest.mark.parametrize("big", [1e308, 1e300, 1e200])
def test_huge_costs_give_right_answers_or_typed_errors(big):
    g = _chain()
    costs = np.full(9, big)
    try:
        tree = hioc.cost_to_go(g, costs, 9)
    except InvalidParameterError as err:
        assert big == 1e308 and "overflow" in str(err)  # 9e308 is past float64
    else:
        assert tree.values[0] == pytest.approx(9 * big)  # right, and finite
        np.testing.assert_array_equal(hioc.most_likely_path(g, costs, 0, 9), np.arange(10))
    # Probabilities at these scales are lost to rounding: refused, never NaN or -1e185.
    for call in (
        lambda: hioc.path_log_probability(g, costs, np.arange(10)),
        lambda: hioc.soft_cost_to_go(g, costs, 9),
        lambda: hioc.soft_cost_to_go(g, costs, 9, horizon=12),
    ):
        with pytest.raises(InvalidParameterError, match="too large|overflow"):
            call()


@pytest.mark.parametrize("scale", [1.0, 1e3, 1e6, 1e11])
def test_log_probability_of_the_only_path_is_zero(scale):
    g = _chain()
    costs = np.full(9, scale)
    assert hioc.path_log_probability(g, costs, np.arange(10)) == 0.0
    assert hioc.path_log_probability(g, costs, np.arange(10), horizon=9) == 0.0


def test_unbounded_work_is_refused_up_front_with_the_estimate():
    g = _chain()
    with pytest.raises(
        InvalidParameterError, match=r"n=1,099,511,627,776 paths needs about .* GiB"
    ):
        hioc.sample_paths(g, np.ones(9), 0, 9, 2**40, np.random.default_rng(0))
    with pytest.raises(InvalidParameterError, match=r"horizon=1000000000 .* needs about 74.5 GiB"):
        hioc.soft_cost_to_go(g, np.ones(9), 9, horizon=10**9)
    with pytest.raises(InvalidParameterError, match=r"horizon=1000000000 .* needs about 74.5 GiB"):
        hioc.most_likely_path(g, np.ones(9), 0, 9, horizon=10**9)
    with pytest.raises(InvalidParameterError, match=r"needs about .* GiB"):
        hioc.expected_edge_visits(g, np.ones(9), 0, 9, horizon=10**9)


@pytest.mark.parametrize("remaining", [2.5, "2", True, np.float64(2.0)])
def test_soft_policy_refuses_non_int_remaining(remaining):
    with pytest.raises(InvalidParameterError, match="remaining must be an int"):
        hioc.soft_policy(_chain(), np.ones(9), 9, horizon=5, remaining=remaining)


def test_sampled_paths_follow_edges_and_match_the_policy(rng):
    # The vectorised path assembly: every path is a valid walk start -> goal, and the first step's
    # frequencies match the soft policy.
    graph = hioc.Graph.from_grid((4, 4), np.ones((4, 4, 1)), connectivity=4)
    costs = np.full(graph.n_edges, 1.5)  # 4 e^-1.5 < 1 per row: finite
    paths = hioc.sample_paths(graph, costs, 0, 15, 4000, rng)
    assert all(p[0] == 0 and p[-1] == 15 and 15 not in p[:-1] for p in paths)
    assert all(np.all(graph.edge_ids(p[:-1], p[1:]) >= 0) for p in paths)
    pi = hioc.soft_policy(graph, costs, 15)
    first = np.array([p[1] for p in paths])
    for e in range(graph.indptr[0], graph.indptr[1]):
        assert np.mean(first == graph.heads[e]) == pytest.approx(pi[e], abs=0.03)
