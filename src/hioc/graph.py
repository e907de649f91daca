"""Directed graphs with cost features, in compressed sparse row (CSR) form.

A :class:`Graph` is validated once, when it is built, so that every algorithm downstream can assume a
clean structure: edges sorted by tail and then by head, no parallel edges, node ids in range, finite
features. Edge ``e`` runs from ``tails[e]`` to ``heads[e]``; the out-edges of node ``u`` are the slice
``indptr[u]:indptr[u + 1]``.

A graph is **immutable**: its arrays are read-only (the graph keeps copies of arrays the caller could
still write to) and its attributes cannot be reassigned, so no later write can break the validated
structure that the compiled kernels rely on. Derive a new graph instead, e.g. with
:meth:`Graph.with_features`.

Features come in one of two kinds, and the cost of an edge is linear in them:

* **edge features** ``(E, d)``: ``cost[e] = edge_features[e] @ w``;
* **node features** ``(N, d)`` (dense or ``scipy.sparse``), the cost of *entering* a node:
  ``cost[e] = node_features[heads[e]] @ w``. Papers 001 and 002 use state features only, and a
  210,000-node, 4.3M-edge joint-space graph could not hold dense edge features.
"""

from __future__ import annotations

import numbers
from collections.abc import Hashable, Sequence
from dataclasses import FrozenInstanceError
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from hioc._graph_arrays import (
    attribute_value,
    check_features,
    check_ids,
    freeze,
    frozen,
    graph_ids,
    raise_csr_fault,
    rows_well_formed,
)
from hioc._grid import grid_arrays
from hioc._validation import (
    as_float_array,
    check_memory,
    check_points,
    param_error,
    short_repr,
)
from hioc.errors import InvalidGraphError, InvalidParameterError

if TYPE_CHECKING:
    import networkx as nx

__all__ = ["Graph"]

_INDEX = np.int32  # node ids and edge heads; 2**31 nodes is far beyond any graph hioc targets
_MAX_NODES = np.iinfo(_INDEX).max


class Graph:
    """A directed graph in CSR form with linear cost features; immutable once built.

    Build one with :meth:`from_edges`, :meth:`from_grid` or :meth:`from_networkx` rather than with the
    constructor, which expects arrays already in canonical CSR order.

    Parameters
    ----------
    indptr : array of int, shape (N + 1,)
        Row pointers: the out-edges of node ``u`` are ``indptr[u]:indptr[u + 1]``.
    heads : array of int, shape (E,)
        Head node of every edge, sorted increasingly within each row.
    edge_features : array of float, shape (E, d), optional
        Cost features of every edge. Exactly one of ``edge_features`` and ``node_features`` is given.
    node_features : array of float or sparse matrix, shape (N, d), optional
        Cost features of entering every node.
    positions : array of float, shape (N, p), optional
        Coordinates of the nodes, used for plots and for geometric builders.
    node_labels : sequence, optional
        Original labels of the nodes (for graphs built from networkx); kept as a tuple.

    Notes
    -----
    Every array attribute (``indptr``, ``heads``, ``tails``, the features, ``positions``,
    ``reverse``, ...) is read-only. Arrays the caller passed in are copied unless they are already
    read-only all the way down (a graph built from another graph's arrays shares them).
    """

    def __init__(
        self,
        indptr: np.ndarray,
        heads: np.ndarray,
        *,
        edge_features: np.ndarray | None = None,
        node_features: np.ndarray | sp.spmatrix | sp.sparray | None = None,
        positions: np.ndarray | None = None,
        node_labels: Sequence[Hashable] | None = None,
    ) -> None:
        indptr = graph_ids("indptr", indptr, "(n_nodes + 1,)")
        heads = graph_ids("heads", heads, "(n_edges,)")
        if indptr.ndim != 1 or indptr.size < 2:
            raise InvalidGraphError(
                f"indptr must be a 1-D integer array of length n_nodes + 1 >= 2 (a graph has at "
                f"least one node); got shape {indptr.shape}."
            )
        n_nodes = indptr.size - 1
        if n_nodes > _MAX_NODES:
            raise InvalidGraphError(f"a graph holds at most {_MAX_NODES} nodes; got {n_nodes}.")
        if heads.ndim != 1:
            raise InvalidGraphError(f"heads must be a 1-D integer array; got shape {heads.shape}.")
        n_edges = heads.size
        self.n_nodes: int = int(n_nodes)
        if heads.dtype.itemsize > np.dtype(_INDEX).itemsize:
            check_ids("heads", heads, n_nodes)  # before the narrowing cast could wrap an id around
        self.indptr: np.ndarray = frozen(indptr, np.int64)
        self.heads: np.ndarray = frozen(heads, _INDEX)
        if not rows_well_formed(self.indptr, self.heads, n_nodes):
            raise_csr_fault(indptr, heads, n_nodes)

        if (edge_features is None) == (node_features is None):
            raise InvalidGraphError(
                "give exactly one of edge_features (E, d) and node_features (N, d); got "
                f"{'both' if edge_features is not None else 'neither'}."
            )
        if edge_features is not None:
            self.feature_kind: str = "edge"
            self.edge_features = check_features("edge_features", edge_features, n_edges, "E")
            self.node_features = None
            self.n_features: int = int(self.edge_features.shape[1])
        else:
            self.feature_kind = "node"
            self.edge_features = None
            self.node_features = check_features("node_features", node_features, n_nodes, "N")
            self.n_features = int(self.node_features.shape[1])

        if positions is not None:
            positions = as_float_array(positions, "positions", f"({n_nodes}, p)", InvalidGraphError)
            if positions.ndim == 1:
                positions = positions[:, None]
            positions = check_points(
                positions, "positions", (n_nodes, "p"), error=InvalidGraphError
            )
            if positions.shape[1] < 1:
                raise InvalidGraphError(
                    f"positions must have shape ({n_nodes}, p) with p >= 1; got {positions.shape}."
                )
            positions = frozen(positions, np.float64)
        self.positions: np.ndarray | None = positions
        if node_labels is not None:
            if isinstance(node_labels, (str, bytes)) or not isinstance(node_labels, Sequence):
                raise InvalidGraphError(
                    f"node_labels must be a sequence of {n_nodes} labels; got "
                    f"{short_repr(node_labels)}."
                )
            if len(node_labels) != n_nodes:
                raise InvalidGraphError(
                    f"node_labels has {len(node_labels)} entries for {n_nodes} nodes."
                )
            node_labels = tuple(node_labels)
        self.node_labels: tuple[Hashable, ...] | None = node_labels
        self.__dict__["_sealed"] = True

    def __setattr__(self, name: str, value: Any) -> None:
        if self.__dict__.get("_sealed", False):
            raise FrozenInstanceError(
                f"a Graph is immutable: cannot assign {name!r}. Build a new graph instead (for "
                "other features, graph.with_features(...))."
            )
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        raise FrozenInstanceError(f"a Graph is immutable: cannot delete {name!r}.")

    def __setstate__(self, state: dict[str, Any]) -> None:
        # Unpickled arrays come back writable: freeze them again (the arrays are the graph's own).
        for value in state.values():
            freeze(value)
        self.__dict__.update(state)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_edges(
        cls,
        n_nodes: int,
        tails: Any,
        heads: Any,
        features: Any = None,
        *,
        node_features: Any = None,
        positions: Any = None,
        node_labels: Sequence[Hashable] | None = None,
    ) -> Graph:
        """Build a graph from an edge list.

        Parameters
        ----------
        n_nodes : int
            Number of nodes N; node ids are ``0 .. N-1``.
        tails, heads : array of int, shape (E,)
            Edge ``i`` runs from ``tails[i]`` to ``heads[i]``. Any order; the graph sorts them, so
            look up an edge's new position with :meth:`edge_ids`. May be empty (a graph without
            edges).
        features : array of float, shape (E, d), optional
            Edge features in the order of ``tails``/``heads``.
        node_features : array of float or sparse matrix, shape (N, d), optional
            Features of entering each node (give this or ``features``).
        positions : array of float, shape (N, p), optional
            Node coordinates.
        node_labels : sequence, optional
            Original labels of the nodes, one per node.
        """
        owner = "Graph.from_edges"
        if (
            not isinstance(n_nodes, numbers.Integral)
            or isinstance(n_nodes, (bool, np.bool_))
            or not 1 <= n_nodes <= _MAX_NODES
        ):
            raise param_error(owner, "n_nodes", f"an int in [1, {_MAX_NODES}]", n_nodes)
        n_nodes = int(n_nodes)
        # indptr, the out-degree count and its cumulative sum: three int64 arrays over the nodes.
        check_memory(
            32.0 * n_nodes,
            f"n_nodes = {n_nodes:,}: a graph of that many nodes",
            "Pass the number of nodes it has.",
        )
        tails = graph_ids("tails", tails, "(E,)")
        heads = graph_ids("heads", heads, "(E,)")
        if tails.shape != heads.shape or tails.ndim != 1:
            raise InvalidGraphError(
                f"tails and heads must be 1-D arrays of the same length; got shapes {tails.shape} "
                f"and {heads.shape}."
            )
        for name, ids in (("tails", tails), ("heads", heads)):
            check_ids(name, ids, n_nodes)
        order = np.lexsort((heads, tails))
        indptr = np.zeros(n_nodes + 1, dtype=np.int64)
        np.cumsum(np.bincount(tails, minlength=n_nodes), out=indptr[1:])
        if features is not None:
            features = as_float_array(features, "features", "(E, d)", InvalidGraphError)
            if features.ndim == 1:
                features = features[:, None]
            if features.ndim != 2 or features.shape[0] != tails.size:
                raise InvalidGraphError(
                    f"features must have shape (E, d), one row per edge: expected {tails.size} "
                    f"rows; got shape {features.shape}."
                )
            features = freeze(features[order])  # a fresh array: the graph may keep it uncopied
        return cls(
            freeze(indptr),
            freeze(heads[order]),
            edge_features=features,
            node_features=node_features,
            positions=positions,
            node_labels=node_labels,
        )

    @classmethod
    def from_grid(
        cls,
        shape: tuple[int, int],
        cell_features: Any,
        *,
        connectivity: int = 8,
        blocked: Any = None,
        scale_by_length: bool = True,
    ) -> Graph:
        """Build a 2-D grid world: one node per cell, edges to the free neighbouring cells.

        Node ``r * width + c`` is the cell in row ``r`` and column ``c``; blocked cells stay nodes
        without edges, so node-indexed arrays reshape to ``shape`` for plotting.

        Parameters
        ----------
        shape : (height, width)
            Two positive ints.
        cell_features : array of float, shape (height, width, d)
            Features of entering each cell, finite; exactly this shape (no reshaping is guessed).
        connectivity : {4, 8}
            4-connected (axis moves) or 8-connected (axis and diagonal moves).
        blocked : array of bool, shape (height, width), optional
            Obstacle cells: no edge enters or leaves them.
        scale_by_length : bool
            If True, an edge's features are the entered cell's features times the step length
            (1 or sqrt(2)), so that costs measure distance travelled; the graph then stores edge
            features. If False, it stores the cell features as node features.
        """
        n, tails, heads, edge_features, node_features, positions = grid_arrays(
            shape, cell_features, connectivity, blocked, scale_by_length, _MAX_NODES
        )
        return cls.from_edges(
            n, tails, heads, edge_features, node_features=node_features, positions=positions
        )

    @classmethod
    def from_networkx(
        cls,
        G: nx.Graph,
        feature_attrs: Sequence[str] | None = None,
        *,
        node_feature_attrs: Sequence[str] | None = None,
    ) -> Graph:
        """Build a graph from a networkx graph (an undirected one gives both directions).

        Node ``i`` of the result is ``list(G.nodes)[i]``; the labels are kept in ``node_labels``.

        Parameters
        ----------
        G : networkx.Graph or networkx.DiGraph
            Multigraphs are refused: merge parallel edges first.
        feature_attrs : sequence of str, optional
            Edge attributes that form the edge features, in order.
        node_feature_attrs : sequence of str, optional
            Node attributes that form the node features (give this or ``feature_attrs``).
        """
        import networkx as nx

        owner = "Graph.from_networkx"
        if not isinstance(G, nx.Graph):
            raise param_error(owner, "G", "a networkx.Graph or networkx.DiGraph", G)
        if G.is_multigraph():
            raise InvalidGraphError(
                "multigraphs are not supported; merge parallel edges first, e.g. nx.DiGraph(G)."
            )
        if (feature_attrs is None) == (node_feature_attrs is None):
            raise InvalidGraphError("give exactly one of feature_attrs and node_feature_attrs.")
        for name, attrs in (
            ("feature_attrs", feature_attrs),
            ("node_feature_attrs", node_feature_attrs),
        ):
            if attrs is not None and (
                isinstance(attrs, (str, bytes))
                or not isinstance(attrs, Sequence)
                or len(attrs) == 0
                or not all(isinstance(a, str) for a in attrs)
            ):
                raise param_error(owner, name, "a non-empty list of attribute names (str)", attrs)
        if G.number_of_nodes() == 0:
            raise InvalidGraphError("G has no nodes; a graph needs at least one node.")
        labels = list(G.nodes)
        index = {label: i for i, label in enumerate(labels)}
        edges = list(G.edges(data=True))
        if not G.is_directed():
            edges = edges + [(v, u, d) for u, v, d in edges if u != v]
        tails = np.array([index[u] for u, _, _ in edges], dtype=np.int64)
        heads = np.array([index[v] for _, v, _ in edges], dtype=np.int64)
        features = node_features = None
        if feature_attrs is not None:
            features = np.empty((len(edges), len(feature_attrs)))
            for i, (u, v, data) in enumerate(edges):
                for j, attr in enumerate(feature_attrs):
                    features[i, j] = attribute_value(
                        data, attr, f"edge ({u!r}, {v!r})", feature_attrs
                    )
        else:
            node_features = np.empty((len(labels), len(node_feature_attrs)))
            for i, label in enumerate(labels):
                data = G.nodes[label]
                for j, attr in enumerate(node_feature_attrs):
                    node_features[i, j] = attribute_value(
                        data, attr, f"node {label!r}", node_feature_attrs
                    )
        return cls.from_edges(
            len(labels), tails, heads, features, node_features=node_features, node_labels=labels
        )

    # ------------------------------------------------------------------ structure
    @property
    def n_edges(self) -> int:
        """Number of directed edges E."""
        return int(self.heads.size)

    @cached_property
    def tails(self) -> np.ndarray:
        """Tail node of every edge, shape (E,)."""
        return freeze(np.repeat(np.arange(self.n_nodes, dtype=_INDEX), np.diff(self.indptr)))

    @cached_property
    def out_degree(self) -> np.ndarray:
        """Number of out-edges of every node, shape (N,)."""
        return freeze(np.diff(self.indptr))

    @cached_property
    def reverse(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """In-edges in CSR form: ``(rev_indptr (N+1,), rev_edges (E,), rev_tails (E,))``.

        The in-edges of node ``v`` are the edge ids ``rev_edges[rev_indptr[v]:rev_indptr[v+1]]``,
        whose tails are ``rev_tails`` over the same slice.
        """
        order = np.argsort(self.heads, kind="stable").astype(np.int64)
        rev_indptr = np.zeros(self.n_nodes + 1, dtype=np.int64)
        np.cumsum(np.bincount(self.heads, minlength=self.n_nodes), out=rev_indptr[1:])
        return freeze(rev_indptr), freeze(order), freeze(self.tails[order])

    # ------------------------------------------------------------------ the graph layer
    # Every module that needs a scipy matrix, components or reachability asks the graph for it, so
    # the CSR structure is turned into a scipy matrix in one place.
    def adjacency(self, weights: Any = None) -> sp.csr_matrix:
        """The graph as an (N, N) scipy CSR matrix, row ``u`` holding the out-edges of ``u``.

        Parameters
        ----------
        weights : array of float, shape (E,), optional
            Finite edge weights in edge order (for example costs, for
            ``scipy.sparse.csgraph.dijkstra``); default: ones. Explicit zeros stay stored, so
            csgraph reads them as zero-cost edges.

        Returns
        -------
        scipy.sparse.csr_matrix, shape (N, N)
            The caller's own matrix (its arrays are fresh copies, free to modify).
        """
        data = self._edge_weights(weights)
        return sp.csr_matrix(
            (data, self.heads.copy(), self.indptr.copy()), shape=(self.n_nodes,) * 2
        )

    def reverse_adjacency(self, weights: Any = None) -> sp.csr_matrix:
        """The reversed graph as an (N, N) CSR matrix: row ``v`` holds the in-edges of ``v``.

        A search from the goal on it gives costs *to* the goal. ``weights`` (E,) are in edge order,
        as for :meth:`adjacency`.
        """
        data = self._edge_weights(weights)
        rev_indptr, rev_edges, rev_tails = self.reverse
        return sp.csr_matrix(
            (data[rev_edges], rev_tails.copy(), rev_indptr.copy()), shape=(self.n_nodes,) * 2
        )

    @cached_property
    def strong_components(self) -> np.ndarray:
        """Strongly connected component label of every node, shape (N,) (computed once)."""
        from scipy.sparse.csgraph import connected_components

        labels = connected_components(self.adjacency(), directed=True, connection="strong")[1]
        return freeze(labels)

    def reaching(self, goal: int) -> np.ndarray:
        """Bool (N,): the nodes from which ``goal`` can be reached along edges (``goal`` included).

        A breadth-first search from ``goal`` on the reversed graph; the last few goals are cached.
        """
        goal = self._check_node(goal, "goal")
        cache = self._reach_cache
        if goal not in cache:
            if len(cache) >= 8:
                cache.pop(next(iter(cache)))
            cache[goal] = self._bfs(self.reverse_adjacency(), goal)
        return cache[goal]

    def reachable_from(self, start: int) -> np.ndarray:
        """Bool (N,): the nodes that can be reached from ``start`` along edges (``start`` included)."""
        return self._bfs(self.adjacency(), self._check_node(start, "start"))

    def _bfs(self, adj: sp.csr_matrix, source: int) -> np.ndarray:
        from scipy.sparse.csgraph import breadth_first_order

        mask = np.zeros(self.n_nodes, dtype=bool)
        mask[breadth_first_order(adj, source, directed=True, return_predecessors=False)] = True
        return freeze(mask)

    @cached_property
    def _reach_cache(self) -> dict[int, np.ndarray]:
        return {}

    def _edge_weights(self, weights: Any) -> np.ndarray:
        if weights is None:
            return np.ones(self.n_edges, dtype=np.float64)
        data = as_float_array(weights, "edge weights", f"({self.n_edges},)")
        if data.shape != (self.n_edges,):
            raise InvalidParameterError(
                f"edge weights must have shape ({self.n_edges},), one per edge; got {data.shape}."
            )
        if not np.all(np.isfinite(data)):
            raise InvalidParameterError(
                f"edge weights must be finite; edge {int(np.flatnonzero(~np.isfinite(data))[0])} "
                "has a NaN or inf weight."
            )
        return np.array(data, dtype=np.float64)  # the matrix's own copy

    def _check_node(self, node: Any, name: str) -> int:
        if (
            isinstance(node, (bool, np.bool_))
            or not isinstance(node, numbers.Integral)
            or not (0 <= node < self.n_nodes)
        ):
            raise InvalidParameterError(
                f"{name} {short_repr(node)} is not a node of the graph (ids 0..{self.n_nodes - 1})."
            )
        return int(node)

    @cached_property
    def _keys(self) -> np.ndarray:
        """``tail * N + head`` of every edge, increasing (edge lookups by binary search)."""
        return freeze(self._keys_of(self.tails, self.heads))

    def _keys_of(self, tails: np.ndarray, heads: np.ndarray) -> np.ndarray:
        return tails.astype(np.int64) * self.n_nodes + heads.astype(np.int64)

    def edge_ids(self, tails: Any, heads: Any) -> np.ndarray:
        """Edge id of every ``(tails[i], heads[i])`` pair, -1 where there is no such edge.

        ``tails`` and ``heads`` are int arrays of one shape (ids outside the graph have no edge);
        the result has that shape.
        """
        tails = graph_ids("tails", tails, "(n,)", InvalidParameterError).astype(np.int64)
        heads = graph_ids("heads", heads, "(n,)", InvalidParameterError).astype(np.int64)
        if tails.shape != heads.shape:
            raise InvalidParameterError(
                f"tails and heads must have the same shape; got {tails.shape} and {heads.shape}."
            )
        in_range = (tails >= 0) & (tails < self.n_nodes) & (heads >= 0) & (heads < self.n_nodes)
        keys = self._keys_of(np.where(in_range, tails, 0), np.where(in_range, heads, 0))
        pos = np.searchsorted(self._keys, keys)
        pos_c = np.minimum(pos, max(self.n_edges - 1, 0))
        found = (pos < self.n_edges) & (self._keys[pos_c] == keys) if self.n_edges else pos < 0
        return np.where(found & in_range, pos_c, -1)

    def successors(self, node: int) -> np.ndarray:
        """Heads of the out-edges of ``node`` (a read-only view)."""
        node = self._check_node(node, "node")
        return self.heads[self.indptr[node] : self.indptr[node + 1]]

    # ------------------------------------------------------------------ costs and features
    def edge_costs(self, weights: Any) -> np.ndarray:
        """Linear edge costs ``c = features @ w``, shape (E,)."""
        w = self._check_weights(weights)
        with np.errstate(over="ignore", invalid="ignore"):
            if self.feature_kind == "edge":
                costs = self.edge_features @ w
            else:
                costs = np.asarray(self.node_features @ w).ravel()[self.heads]
        if not np.all(np.isfinite(costs)):
            raise InvalidParameterError(
                f"the edge costs features @ weights overflow to inf or NaN (weights up to "
                f"{np.abs(w).max():.3g}); give smaller weights."
            )
        return costs

    def feature_counts(self, edge_visits: Any) -> np.ndarray:
        """Feature counts ``sum_e visits[e] * f_e``, shape (d,), for edge visit counts (E,)."""
        visits = check_points(edge_visits, "edge_visits", (self.n_edges,))
        with np.errstate(over="ignore", invalid="ignore"):
            if self.feature_kind == "edge":
                counts = visits @ self.edge_features
            else:
                node_visits = np.bincount(self.heads, weights=visits, minlength=self.n_nodes)
                counts = np.asarray(self.node_features.T @ node_visits).ravel()
        if not np.all(np.isfinite(counts)):
            raise InvalidParameterError(
                f"the feature counts of these edge_visits overflow (visits up to "
                f"{np.abs(visits).max():.3g}); give visit counts of a sensible size."
            )
        return counts

    def with_features(self, edge_features: Any = None, *, node_features: Any = None) -> Graph:
        """The same structure with other features (shares the structure arrays)."""
        return Graph(
            self.indptr,
            self.heads,
            edge_features=edge_features,
            node_features=node_features,
            positions=self.positions,
            node_labels=self.node_labels,
        )

    def _check_weights(self, weights: Any) -> np.ndarray:
        w = as_float_array(weights, "weights", f"({self.n_features},)")
        if w.shape != (self.n_features,) or not np.all(np.isfinite(w)):
            raise InvalidParameterError(
                f"weights must be a finite array of shape ({self.n_features},) to match the "
                f"graph's {self.n_features} features; got shape {w.shape}"
                + ("" if w.shape != (self.n_features,) else " with non-finite entries")
                + "."
            )
        return w

    def __repr__(self) -> str:
        return (
            f"Graph(n_nodes={self.n_nodes}, n_edges={self.n_edges}, "
            f"n_features={self.n_features}, feature_kind={self.feature_kind!r})"
        )
