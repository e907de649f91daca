"""Value features ``f_v(o, a)`` for inverse optimal heuristic control (paper 000, Eq. 2).

Value features are behavioural-cloning features of an observation and a candidate action. The
observation is a :class:`hioc.Decision` (:mod:`hioc.data`): the graph, the goal, the current node,
the candidate actions (edge paths), and the ``history`` of the trip so far (and a free ``info``
dict), so a feature can depend on where the agent has been, which an MDP state of one node cannot.

Every value feature works on many decisions at once, :meth:`ValueFeatures.transform` on a
:class:`hioc.decisions.DecisionArrays` giving one row per candidate action; the default loops over
the decisions and calls ``__call__`` on each. The road features of Sec. 5.2 are vectorised over all
decisions (one sort of the stored trips, one search per candidate), and their ``__call__`` is
``transform`` on one decision, so there is one implementation; :class:`AngleHistory`'s
``transform`` is vectorised beside its ``__call__`` and equal to it to the last bit.

Write one in a few lines, either as a function::

    from hioc.value_features import FunctionValueFeatures

    def is_diagonal(decision):
        # one row per candidate action, one column per feature
        rc = decision.graph.positions
        step = rc[decision.ends] - rc[decision.node]
        return (np.abs(step).sum(axis=1) == 2).astype(float)[:, None]

    vf = FunctionValueFeatures(is_diagonal, n_features=1, names=("diagonal",))

or by subclassing :class:`ValueFeatures` and implementing ``__call__(decision) -> (n_actions, k)``.

Worked examples from the paper:

* :class:`RevisitedSegment` and :class:`RevisitedIntersection`, the two road features of Sec. 5.2;
* :class:`AngleHistory`, the angle-history (momentum) features of Sec. 5.3.

Combine several with :class:`StackedValueFeatures`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from hioc.decisions import DecisionArrays
from hioc.errors import InvalidParameterError

if TYPE_CHECKING:
    from hioc.data import Decision

__all__ = [
    "AngleHistory",
    "FunctionValueFeatures",
    "RevisitedIntersection",
    "RevisitedSegment",
    "StackedValueFeatures",
    "ValueFeatures",
    "value_features_from_config",
]


class ValueFeatures(ABC):
    """The interface: ``n_features``, ``names``, ``__call__(decision) -> (n_actions, n_features)``.

    Subclasses that can be rebuilt from JSON return ``{"name": ..., "params": {...}}`` from
    :meth:`get_config` (so that a saved model reloads them); the default returns ``None``.
    """

    n_features: int
    names: tuple[str, ...]

    @abstractmethod
    def __call__(self, decision: Decision) -> np.ndarray:
        """Value features of every candidate action, shape (n_actions, n_features)."""

    def transform(self, decisions: DecisionArrays) -> np.ndarray:
        """Value features of every candidate action of every decision, shape (A, n_features).

        Rows follow the flat action order of ``decisions`` (decision ``i``'s actions are rows
        ``offsets[i]:offsets[i + 1]``). The default calls ``self(decision)`` on every decision and
        checks its shape and finiteness; vectorised subclasses override it.
        """
        k = int(self.n_features)
        rows = []
        traj = decisions.trajectory
        for i, dec in enumerate(decisions.decisions):
            f = np.asarray(self(dec), dtype=np.float64)
            if f.shape != (dec.n_actions, k):
                raise InvalidParameterError(
                    f"value features of decision {i} (trajectory {int(traj[i])}, node "
                    f"{dec.node}) have shape {f.shape}; expected (n_actions, n_features) = "
                    f"({dec.n_actions}, {k}). Return one row per candidate action."
                )
            if not np.all(np.isfinite(f)):
                raise InvalidParameterError(
                    f"value features of decision {i} (trajectory {int(traj[i])}, node "
                    f"{dec.node}) hold non-finite values {f[~np.isfinite(f)][:3].tolist()}; value "
                    "features must be finite."
                )
            rows.append(f)
        return np.concatenate(rows, axis=0)

    def get_config(self) -> dict[str, Any] | None:
        """JSON-serialisable description, or ``None`` when the features cannot be saved."""
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_features={self.n_features})"


class FunctionValueFeatures(ValueFeatures):
    """Value features from a plain function ``fn(decision) -> (n_actions, n_features)``.

    Parameters
    ----------
    fn : callable
    n_features : int
    names : sequence of str, optional
    """

    def __init__(
        self,
        fn: Callable[[Decision], Any],
        n_features: int,
        names: Sequence[str] | None = None,
    ) -> None:
        if not callable(fn):
            raise InvalidParameterError(f"fn must be callable; got {fn!r}.")
        self.fn = fn
        self.n_features = _check_count("n_features", n_features)
        self.names = _names(names, self.n_features, getattr(fn, "__name__", "f"))

    def __call__(self, decision: Decision) -> np.ndarray:
        return np.asarray(self.fn(decision), dtype=np.float64)


class StackedValueFeatures(ValueFeatures):
    """Several value features side by side (their columns concatenated in order)."""

    def __init__(self, *parts: ValueFeatures) -> None:
        if not parts or not all(isinstance(p, ValueFeatures) for p in parts):
            raise InvalidParameterError(
                f"StackedValueFeatures needs one or more ValueFeatures; got {parts!r}."
            )
        self.parts = tuple(parts)
        self.n_features = sum(p.n_features for p in parts)
        self.names = tuple(n for p in parts for n in p.names)

    def __call__(self, decision: Decision) -> np.ndarray:
        cols = []
        for p in self.parts:
            f = np.asarray(p(decision), dtype=np.float64)
            if f.shape != (decision.n_actions, p.n_features):
                raise InvalidParameterError(
                    f"{p!r} returned shape {f.shape}; expected ({decision.n_actions}, "
                    f"{p.n_features})."
                )
            cols.append(f)
        return np.concatenate(cols, axis=1)

    def transform(self, decisions: DecisionArrays) -> np.ndarray:
        cols = []
        for p in self.parts:
            f = np.asarray(p.transform(decisions), dtype=np.float64)
            if f.shape != (decisions.n_actions_total, p.n_features):
                raise InvalidParameterError(
                    f"{p!r}.transform returned shape {f.shape}; expected "
                    f"({decisions.n_actions_total}, {p.n_features})."
                )
            cols.append(f)
        return np.concatenate(cols, axis=1)

    def get_config(self) -> dict[str, Any] | None:
        configs = [p.get_config() for p in self.parts]
        if any(c is None for c in configs):
            return None
        return {"name": "StackedValueFeatures", "params": {"parts": configs}}


class RevisitedSegment(ValueFeatures):
    """Sec. 5.2: "Has the driver previously driven on this road segment on this trip?"

    One feature per action: 1 if the action drives on a segment already driven on this trip (from
    the decision's ``history``), else 0.

    Parameters
    ----------
    segment_of_node : array of int, shape (N,), or "nodes", optional
        For graphs whose nodes are road segments (the taxi MDP's state is the last segment driven),
        the segment id of every node, or ``"nodes"`` when every node is its own segment; an action
        drives on the segments of the nodes it enters, and the trip has driven the segments of its
        history nodes. If ``None``, road segments are the graph's edges (nodes are intersections):
        an action drives on its edges, and the trip has driven the edges between consecutive
        history nodes.
    """

    def __init__(self, segment_of_node: Any = None) -> None:
        self.by_node = isinstance(segment_of_node, str) and segment_of_node == "nodes"
        if isinstance(segment_of_node, str) and not self.by_node:
            raise InvalidParameterError(
                f'segment_of_node must be None, "nodes" or a (N,) int array; got {segment_of_node!r}.'
            )
        self.segment_of_node = (
            None if segment_of_node is None or self.by_node else _int_map(segment_of_node)
        )
        self.n_features = 1
        self.names = ("revisited_segment",)

    def __call__(self, decision: Decision) -> np.ndarray:
        return self.transform(DecisionArrays.from_decisions([[decision]]))

    def transform(self, decisions: DecisionArrays) -> np.ndarray:
        arr = decisions
        heads = _edge_heads(arr)
        if self.by_node:
            driven, query = arr.history, heads
            stops = arr.history_stop
        elif self.segment_of_node is None:
            if len(arr.graphs) > 1:
                return super().transform(arr)
            # Segments are edges: position p of the stored trips drove edge (h[p], h[p + 1]).
            h = arr.history
            driven = np.full(h.size, -1, dtype=np.int64)
            if h.size > 1:
                driven[:-1] = arr.graphs[0].edge_ids(h[:-1], h[1:])
            query = arr.edges
            stops = arr.history_stop - 1  # the last history node starts no driven edge
        else:
            seg = self.segment_of_node
            for g in arr.graphs:
                _lookup(seg, g.n_nodes, "segment_of_node")
            driven, query = seg[arr.history], seg[heads]
            stops = arr.history_stop
        owner = _edge_decision(arr)
        hit = _in_spans(driven, arr.history_start[owner], stops[owner], query)
        act = np.repeat(np.arange(arr.n_actions_total), arr.action_lengths)
        out = np.bincount(act, weights=hit, minlength=arr.n_actions_total) > 0
        return out.astype(np.float64)[:, None]

    def get_config(self) -> dict[str, Any]:
        m = self.segment_of_node
        value = "nodes" if self.by_node else (None if m is None else m.tolist())
        return {"name": "RevisitedSegment", "params": {"segment_of_node": value}}


class RevisitedIntersection(ValueFeatures):
    """Sec. 5.2: "Does this road segment lead to an intersection met before on this trip?"

    One feature per action: 1 if the intersection that the action leads to (that of its end node)
    is the intersection of a node already on the trip's history, else 0.

    Parameters
    ----------
    intersection_of : array of int, shape (N,), optional
        The intersection every node sits at or leads to (for segment nodes: the intersection at the
        segment's end). ``None`` means nodes are intersections (identity map).
    """

    def __init__(self, intersection_of: Any = None) -> None:
        self.intersection_of = None if intersection_of is None else _int_map(intersection_of)
        self.n_features = 1
        self.names = ("revisited_intersection",)

    def __call__(self, decision: Decision) -> np.ndarray:
        return self.transform(DecisionArrays.from_decisions([[decision]]))

    def transform(self, decisions: DecisionArrays) -> np.ndarray:
        arr = decisions
        if self.intersection_of is None:
            met, reached = arr.history, arr.ends
        else:
            inter = self.intersection_of
            for g in arr.graphs:
                _lookup(inter, g.n_nodes, "intersection_of")
            met, reached = inter[arr.history], inter[arr.ends]
        dec = arr.action_decision
        hit = _in_spans(met, arr.history_start[dec], arr.history_stop[dec], reached)
        return hit.astype(np.float64)[:, None]

    def get_config(self) -> dict[str, Any]:
        m = self.intersection_of
        return {
            "name": "RevisitedIntersection",
            "params": {"intersection_of": None if m is None else m.tolist()},
        }


class AngleHistory(ValueFeatures):
    """Angles between an action's displacement and the previous displacements (Sec. 5.3).

    For the action's displacement ``d_a = x(T(o, a)) - x(s_t)`` and the trip's last ``n_lags``
    displacements ``d_j = x(h_{-j}) - x(h_{-j-1})`` (``h`` the history), feature ``j`` is the
    unsigned turning angle ``angle(d_a, d_j)`` in ``[0, pi]`` (0 where the history is too short or a
    displacement has zero length). With a positive weight these features ask for smooth motion, a
    momentum a one-node MDP state cannot hold.

    Parameters
    ----------
    n_lags : int
        Number of previous displacements.
    positions : array of float, shape (N, p), optional
        Node coordinates (default: ``graph.positions``).
    squared : bool
        Use ``angle ** 2`` instead of the angle.
    """

    def __init__(self, n_lags: int = 2, *, positions: Any = None, squared: bool = False) -> None:
        self.n_lags = _check_count("n_lags", n_lags)
        self.positions = None if positions is None else np.asarray(positions, dtype=np.float64)
        self.squared = bool(squared)
        self.n_features = self.n_lags
        self.names = tuple(f"angle_lag{j + 1}" for j in range(self.n_lags))

    def _positions(self, graph: Any) -> np.ndarray:
        x = graph.positions if self.positions is None else self.positions
        if x is None or x.shape[0] != graph.n_nodes:
            raise InvalidParameterError(
                "AngleHistory needs node positions: build the graph with positions or pass "
                f"positions of shape ({graph.n_nodes}, p)."
            )
        return x

    def __call__(self, decision: Decision) -> np.ndarray:
        x = self._positions(decision.graph)
        hist = decision.history
        d_a = x[decision.ends] - x[decision.node]  # (n_actions, p)
        out = np.zeros((decision.n_actions, self.n_lags))
        for j in range(min(self.n_lags, hist.size - 1)):
            d_j = x[hist[-1 - j]] - x[hist[-2 - j]]
            out[:, j] = _angle(d_a, d_j)
        return out**2 if self.squared else out

    def transform(self, decisions: DecisionArrays) -> np.ndarray:
        """``__call__`` on every decision, vectorised over the decisions (equal to the last bit).

        The arithmetic is that of ``__call__`` element by element. Its one BLAS product,
        ``d_a @ d_j`` over a decision's moving actions, is batched over the decisions (and lags)
        with the same number of moving actions: the same gemv per decision as ``__call__``,
        whose rounding depends on that number.
        """
        arr = decisions
        if len(arr.graphs) > 1:
            return super().transform(arr)
        x = self._positions(arr.graphs[0])
        n_lags, p = self.n_lags, x.shape[1]
        m_dec, sizes = arr.n_decisions, arr.offsets[1:] - arr.offsets[:-1]
        dec = np.repeat(np.arange(m_dec), sizes)  # the decision of every action
        d_a = x[arr.ends] - x[arr.node[dec]]  # (A, p)
        na = np.sqrt(np.add.reduce(d_a * d_a, axis=1))  # np.linalg.norm(d_a, axis=1)
        # The previous displacements d_j of every decision, (M, n_lags, p); 0 beyond the history.
        lags = np.arange(n_lags)
        has = (arr.history_stop - arr.history_start - 1)[:, None] > lags
        at = np.where(has, arr.history_stop[:, None] - 1 - lags, 0)  # the later node of d_j
        d_j = x[arr.history[at]] - x[arr.history[at - 1]]
        d_j[~has] = 0.0
        nj = np.sqrt(np.add.reduce(d_j * d_j, axis=2))  # norm(d_j), as sqrt(d_j . d_j)
        moves = na > 0
        ok = moves[:, None] & (nj[dec] > 0)  # (A, n_lags)
        moving = np.arange(dec.size) if moves.all() else np.flatnonzero(moves)
        per_dec = np.bincount(dec[moving], minlength=m_dec)  # moving actions of every decision
        cos = np.zeros((dec.size, n_lags))
        lo, hi = per_dec.min(), per_dec.max()
        for m in [lo] if lo == hi else np.unique(per_dec[per_dec > 0]):
            if m == 0:
                continue
            sel = moving if lo == hi else moving[per_dec[dec[moving]] == m]
            owner = dec[sel[::m]]
            dots = np.matmul(d_a[sel].reshape(-1, 1, m, p), d_j[owner][:, :, :, None])[..., 0]
            den = na[sel, None] * nj[owner].repeat(m, axis=0)
            num = dots.transpose(0, 2, 1).reshape(-1, n_lags)  # (K m, n_lags), by action
            cos[sel] = np.divide(num, den, out=np.zeros_like(num), where=ok[sel])
        out = np.where(ok, np.arccos(np.clip(cos, -1.0, 1.0)), 0.0)
        return out**2 if self.squared else out

    def get_config(self) -> dict[str, Any]:
        return {
            "name": "AngleHistory",
            "params": {
                "n_lags": self.n_lags,
                "positions": None if self.positions is None else self.positions.tolist(),
                "squared": self.squared,
            },
        }


def _edge_heads(arr: DecisionArrays) -> np.ndarray:
    """Head node of every stored action edge, shape (L,) (each on its decision's graph)."""
    if len(arr.graphs) == 1:
        return arr.graphs[0].heads[arr.edges]
    graph_of_edge = arr.graph_index[_edge_decision(arr)]
    heads = np.empty(arr.edges.size, dtype=np.int64)
    for k, g in enumerate(arr.graphs):
        sel = graph_of_edge == k
        heads[sel] = g.heads[arr.edges[sel]]
    return heads


def _edge_decision(arr: DecisionArrays) -> np.ndarray:
    """Decision of every stored action edge, shape (L,)."""
    return np.repeat(arr.action_decision, arr.action_lengths)


def _in_spans(
    values: np.ndarray, starts: np.ndarray, stops: np.ndarray, query: np.ndarray
) -> np.ndarray:
    """Bool (Q,): whether ``query[q]`` occurs in ``values[starts[q]:stops[q]]``, vectorised.

    ``query[q]`` occurs in the span iff its first occurrence at or after ``starts[q]`` lies before
    ``stops[q]``. Sorting ``values`` by (value, position) once, that first occurrence is one binary
    search per query: O((P + Q) log P) for P stored values and Q queries, whatever the spans.
    """
    values = np.asarray(values, dtype=np.int64)
    query = np.asarray(query, dtype=np.int64)
    n = values.size
    if n == 0 or query.size == 0:
        return np.zeros(query.size, dtype=bool)
    low = min(int(values.min()), int(query.min()))
    order = np.lexsort((np.arange(n), values))  # by value, then by position
    key = (values[order] - low) * (n + 1) + order
    at = np.searchsorted(key, (query - low) * (n + 1) + starts)
    inside = at < n
    at = np.minimum(at, n - 1)
    pos = order[at]
    return inside & (values[pos] == query) & (pos < stops)


def _angle(d_a: np.ndarray, d_j: np.ndarray) -> np.ndarray:
    na = np.linalg.norm(d_a, axis=1)
    nj = float(np.linalg.norm(d_j))
    ok = (na > 0) & (nj > 0)
    cos = np.zeros(d_a.shape[0])
    cos[ok] = (d_a[ok] @ d_j) / (na[ok] * nj)
    return np.where(ok, np.arccos(np.clip(cos, -1.0, 1.0)), 0.0)


_REGISTRY: dict[str, Callable[..., ValueFeatures]] = {
    "RevisitedSegment": RevisitedSegment,
    "RevisitedIntersection": RevisitedIntersection,
    "AngleHistory": AngleHistory,
}


def value_features_from_config(config: dict[str, Any]) -> ValueFeatures:
    """Rebuild value features from :meth:`ValueFeatures.get_config` output."""
    name = config.get("name") if isinstance(config, dict) else None
    if name == "StackedValueFeatures":
        return StackedValueFeatures(
            *(value_features_from_config(c) for c in config["params"]["parts"])
        )
    if name not in _REGISTRY:
        raise InvalidParameterError(
            f"unknown value-feature config {config!r}; known: {sorted(_REGISTRY)} and "
            "StackedValueFeatures. Pass user-defined value features explicitly."
        )
    return _REGISTRY[name](**config["params"])


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InvalidParameterError(f"{name} must be a positive int; got {value!r}.")
    return int(value)


def _names(names: Sequence[str] | None, k: int, stem: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{stem}_{j}" for j in range(k)) if k > 1 else (stem,)
    names = tuple(str(n) for n in names)
    if len(names) != k:
        raise InvalidParameterError(f"names has {len(names)} entries for {k} features.")
    return names


def _int_map(values: Any) -> np.ndarray:
    m = np.asarray(values)
    if m.ndim != 1 or (m.size and not np.issubdtype(m.dtype, np.integer)):
        raise InvalidParameterError(
            f"a node map must be a 1-D integer array with one entry per node; got shape {m.shape} "
            f"and dtype {m.dtype}."
        )
    return m.astype(np.int64)


def _lookup(m: np.ndarray, n_nodes: int, name: str) -> np.ndarray:
    if m.size != n_nodes:
        raise InvalidParameterError(
            f"{name} has {m.size} entries but the graph has {n_nodes} nodes; give one per node."
        )
    return m
