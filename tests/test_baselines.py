"""Baselines without a cost (hioc.baselines): the Markov model and the random guess, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from hioc.baselines import markov_edge_probabilities, uniform_edge_probabilities
from hioc.errors import InvalidParameterError
from hioc.graph import Graph


def test_markov_model_by_hand():
    # Node 0 has out-edges to 1 and 2; node 1 to 0. Training moves: 0->1 three times, 0->2 once.
    g = Graph.from_edges(3, [0, 0, 1], [1, 2, 0], np.ones((3, 1)))
    e01, e02, e10 = g.edge_ids([0, 0, 1], [1, 2, 0])
    p = markov_edge_probabilities(g, np.array([e01, e01, e01, e02]), alpha=0.5)
    assert p[e01] == pytest.approx(3.5 / 5)
    assert p[e02] == pytest.approx(1.5 / 5)
    assert p[e10] == pytest.approx(1.0)  # a single option, never seen: still certain


def test_markov_probabilities_sum_to_one_at_every_node():
    rng = np.random.default_rng(0)
    g = Graph.from_edges(5, [0, 0, 0, 1, 1, 2, 3, 4], [1, 2, 3, 0, 4, 3, 4, 0], np.ones((8, 1)))
    p = markov_edge_probabilities(g, rng.integers(0, g.n_edges, 30), alpha=0.3)
    np.testing.assert_allclose(np.bincount(g.tails, weights=p), 1.0)
    np.testing.assert_allclose(np.bincount(g.tails, weights=uniform_edge_probabilities(g)), 1.0)


@pytest.mark.parametrize("alpha", [0.0, -1.0, float("nan")])
def test_markov_refuses_a_non_positive_alpha(alpha):
    g = Graph.from_edges(2, [0, 1], [1, 0], np.ones((2, 1)))
    with pytest.raises(
        InvalidParameterError, match="'alpha' parameter of markov_edge_probabilities"
    ):
        markov_edge_probabilities(g, [0], alpha=alpha)


def test_markov_refuses_edges_of_another_graph():
    g = Graph.from_edges(2, [0, 1], [1, 0], np.ones((2, 1)))
    with pytest.raises(InvalidParameterError, match=r"edge ids in \[0, 2\)"):
        markov_edge_probabilities(g, [0, 5])
