"""Node costs and feature counts from histogram bins equal those of the one-hot column matrix."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hioc.estimators.binned import binned_costs, binned_counts, head_costs, head_sums


@st.composite
def binned(draw):
    sizes = draw(st.lists(st.integers(1, 6), min_size=1, max_size=5))
    n = draw(st.integers(0, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    bins = np.stack([rng.integers(0, s, n) for s in sizes], axis=1).astype(np.uint8)
    return bins.reshape(n, len(sizes)), offsets, rng


@settings(max_examples=60, deadline=None)
@given(binned())
def test_binned_routes_equal_the_column_matrix(case):
    bins, offsets, rng = case
    d = int(offsets[-1])
    w = rng.uniform(-2.0, 2.0, d)
    node_w = rng.uniform(0.0, 3.0, bins.shape[0])
    columns = bins.astype(np.int64) + offsets[:-1]
    np.testing.assert_allclose(binned_costs(bins, offsets, w), w[columns].sum(axis=1),
                               rtol=1e-13, atol=1e-13)  # fmt: skip
    # The same accumulation order as bincount over the row-major columns: equal to the last bit.
    expected = np.bincount(columns.ravel(), weights=np.repeat(node_w, bins.shape[1]), minlength=d)
    np.testing.assert_array_equal(binned_counts(bins, offsets, node_w, d), expected)


def test_every_node_adds_its_weight_once_per_group():
    # Three groups of sizes 2, 3, 1 (D = 6): each node's weight lands in exactly one column of each
    # group, so every group's columns sum to the total weight.
    offsets = np.array([0, 2, 5, 6])
    bins = np.array([[1, 0, 0], [0, 2, 0], [1, 2, 0]], dtype=np.uint8)
    counts = binned_counts(bins, offsets, np.array([1.0, 10.0, 100.0]), 6)
    np.testing.assert_array_equal(counts, [10.0, 101.0, 1.0, 0.0, 110.0, 111.0])
    np.testing.assert_array_equal(binned_costs(bins, offsets, np.arange(6.0)), [8.0, 9.0, 10.0])


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 30), st.integers(0, 200), st.integers(0, 2**32 - 1))
def test_head_costs_and_sums_equal_numpys_gather_and_bincount(n, e, seed):
    # The edge side of a node-cost model: the gather with its minimum, and the per-node sums of
    # the in-edges' values in bincount's order (so the same floats to the last bit).
    rng = np.random.default_rng(seed)
    heads = rng.integers(0, n, e).astype(np.int32)
    node_cost = rng.uniform(-1.0, 3.0, n)
    values = rng.exponential(1.0, e)
    costs, low = head_costs(node_cost, heads)
    np.testing.assert_array_equal(costs, node_cost[heads])
    assert low == (node_cost[heads].min() if e else np.inf)
    sums = head_sums(heads, values, n)
    assert sums.tobytes() == np.bincount(heads, weights=values, minlength=n).tobytes()
