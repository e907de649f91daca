"""Baseline predictors that learn no cost: the yardsticks a fitted model must beat.

* :func:`markov_edge_probabilities`: the Markov model of paper 000, Table 2: next-edge frequencies
  given the current node, smoothed, with no knowledge of the destination;
* :func:`uniform_edge_probabilities`: the random guess (every out-edge equally likely).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc.errors import InvalidParameterError
from hioc.graph import Graph

__all__ = ["markov_edge_probabilities", "uniform_edge_probabilities"]


def markov_edge_probabilities(graph: Graph, train_edges: Any, alpha: float = 0.5) -> np.ndarray:
    """Smoothed next-edge frequencies given the current node, shape (E,).

    ``p(e | u) = (n(e) + alpha) / (n(u) + alpha |out(u)|)`` for an out-edge ``e`` of ``u``, where
    ``n(e)`` counts the training steps along ``e`` (every step, whatever its destination) and
    ``n(u)`` the steps out of ``u``. On a segment graph (nodes = road segments) this is the
    next-segment model given the current segment. Every node's out-edge probabilities sum to one.

    Parameters
    ----------
    graph : Graph
    train_edges : array of int, shape (S,)
        Edge id of every training step.
    alpha : float
        Add-alpha smoothing, in (0, inf).

    Raises
    ------
    InvalidParameterError
        When ``alpha`` is not positive or an edge id is out of range.
    """
    if not (isinstance(alpha, int | float) and alpha > 0):
        raise InvalidParameterError(
            f"The 'alpha' parameter of markov_edge_probabilities must be a float in (0, inf). Got "
            f"{alpha!r} instead."
        )
    edges = np.asarray(train_edges, np.int64)
    if edges.size and (edges.min() < 0 or edges.max() >= graph.n_edges):
        raise InvalidParameterError(
            f"train_edges must be edge ids in [0, {graph.n_edges}); got values in "
            f"[{edges.min()}, {edges.max()}]. Pass the edges of this graph's steps."
        )
    counts = np.bincount(edges, minlength=graph.n_edges).astype(float)
    totals = np.bincount(graph.tails, weights=counts, minlength=graph.n_nodes)
    return (counts + alpha) / (totals + alpha * graph.out_degree)[graph.tails]


def uniform_edge_probabilities(graph: Graph) -> np.ndarray:
    """The random guess: ``1 / |out(u)|`` for every out-edge of ``u``, shape (E,)."""
    return 1.0 / graph.out_degree[graph.tails].astype(float)
