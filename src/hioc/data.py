"""The data records every model reads: demonstrations, decisions and continuous trajectories.

* :class:`Demonstration`: a node path of a :class:`hioc.Graph` that ends at its goal (MaxEnt IOC,
  and the trips that Gibbs IOC / IOHC turn into decisions).
* :class:`Decision`: one observation of paper 000 (Sec. 2.2) -- node, goal, candidate actions (short
  edge paths from the node), the one taken, the trip so far. Many decisions in flat arrays, the
  form value features and the Gibbs losses work on, are a :class:`hioc.decisions.DecisionArrays`.
* :class:`Trajectory`: a continuous demonstration, configurations sampled at strictly increasing
  times, with an optional reference to the scene it was recorded in (arm, LQR and pedestrian data).

All are frozen dataclasses that validate their shapes in ``__post_init__`` and raise
:class:`hioc.InvalidDemonstrationError` (or :class:`hioc.NoPathError` when a demonstrated step
cannot reach its goal) with a message that names the bad value.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hioc._validation import as_float_array
from hioc.errors import InvalidDemonstrationError
from hioc.graph import Graph
from hioc.planning import check_node

__all__ = ["Decision", "Demonstration", "Trajectory"]


# ----------------------------------------------------------------------------- node paths
@dataclass(frozen=True, eq=False)
class Demonstration:
    """A demonstrated path: a node sequence of a graph that ends at its goal.

    Parameters
    ----------
    graph : Graph
    nodes : array of int, shape (T + 1,)
        The visited nodes, ``nodes[0]`` the start and ``nodes[-1]`` the goal. Consecutive nodes must be
        joined by an edge, and the path must not pass through the goal before its end (the goal is
        absorbing in the MaxEnt path distribution).

    Attributes
    ----------
    edges : array of int, shape (T,)
        Edge ids along the path.
    """

    graph: Graph
    nodes: np.ndarray
    edges: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.graph, Graph):
            raise InvalidDemonstrationError(
                f"a Demonstration needs a hioc.Graph; got {type(self.graph).__name__}."
            )
        nodes = as_node_ids(self.nodes, "a demonstration's nodes")
        if nodes.ndim != 1 or nodes.size < 2 or not np.issubdtype(nodes.dtype, np.integer):
            raise InvalidDemonstrationError(
                f"a demonstration's nodes must be a 1-D integer array of at least 2 nodes; got "
                f"shape {nodes.shape} and dtype {nodes.dtype}."
            )
        bad = np.flatnonzero((nodes < 0) | (nodes >= self.graph.n_nodes))
        if bad.size:
            raise InvalidDemonstrationError(
                f"node {int(nodes[bad[0]])} at position {int(bad[0])} is not a node of the graph "
                f"(ids 0..{self.graph.n_nodes - 1})."
            )
        edges = self.graph.edge_ids(nodes[:-1], nodes[1:])
        missing = np.flatnonzero(edges < 0)
        if missing.size:
            i = int(missing[0])
            raise InvalidDemonstrationError(
                f"demonstration step {i} goes from node {int(nodes[i])} to node {int(nodes[i + 1])}, "
                "but the graph has no such edge. Project continuous demonstrations onto the graph "
                "first, or fix the node sequence."
            )
        early = np.flatnonzero(nodes[:-1] == nodes[-1])
        if early.size:
            raise InvalidDemonstrationError(
                f"the demonstration reaches its goal node {int(nodes[-1])} at step {int(early[0])}, "
                "before its end; the goal is absorbing, so cut the path at its first arrival."
            )
        nodes = nodes.astype(np.int64)  # a copy: the caller's array stays the caller's
        edges = np.array(edges, dtype=np.int64)
        nodes.flags.writeable = False  # read-only, so no later write can reach a kernel
        edges.flags.writeable = False
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "edges", edges)

    @property
    def start(self) -> int:
        """First node."""
        return int(self.nodes[0])

    @property
    def goal(self) -> int:
        """Last node."""
        return int(self.nodes[-1])

    def feature_counts(self) -> np.ndarray:
        """Summed cost features along the path, shape (d,)."""
        visits = np.bincount(self.edges, minlength=self.graph.n_edges).astype(np.float64)
        return self.graph.feature_counts(visits)

    def cost(self, costs: np.ndarray) -> float:
        """Total cost of the path under edge costs (E,)."""
        return float(np.sum(np.asarray(costs)[self.edges]))


# -------------------------------------------------------------------------- continuous paths
@dataclass(frozen=True, eq=False)
class Trajectory:
    """A continuous demonstration: configurations sampled at strictly increasing times.

    Parameters
    ----------
    times : array of float, shape (T,)
        Sample times, finite and strictly increasing (seconds, or any monotone clock).
    configurations : array of float, shape (T, n)
        The configuration at every time (joint angles of an arm, a pedestrian's position, an LQR
        state); finite. A 1-D array of length T is read as ``n = 1``.
    scene : object, optional
        The scene the trajectory was recorded in (obstacles, a map): kept by reference, not copied.
    name : str, optional
        A label for messages and tables.

    Attributes
    ----------
    n_samples : int
        ``T``.
    n_dims : int
        ``n``.
    """

    times: np.ndarray
    configurations: np.ndarray
    scene: Any = None
    name: str | None = None

    def __post_init__(self) -> None:
        label = "a Trajectory" if self.name is None else f"trajectory {self.name!r}"
        t = as_float_array(self.times, f"the times of {label}", "(T,)", InvalidDemonstrationError)
        if t.ndim != 1 or t.size < 1:
            raise InvalidDemonstrationError(
                f"the times of {label} must be a non-empty 1-D array of numbers; got shape "
                f"{t.shape} and dtype {t.dtype}."
            )
        t = t.astype(np.float64)
        if not np.all(np.isfinite(t)):
            i = int(np.flatnonzero(~np.isfinite(t))[0])
            raise InvalidDemonstrationError(
                f"the times of {label} must be finite; sample {i} is at {t[i]}."
            )
        step = np.diff(t)
        if np.any(step <= 0):
            i = int(np.flatnonzero(step <= 0)[0])
            raise InvalidDemonstrationError(
                f"the times of {label} must be strictly increasing; sample {i + 1} is at "
                f"{t[i + 1]!r}, not after sample {i} at {t[i]!r}. Sort the samples and drop "
                "repeated times."
            )
        q = as_float_array(
            self.configurations,
            f"the configurations of {label}",
            "(T, n)",
            InvalidDemonstrationError,
        )
        if q.ndim == 1:
            q = q[:, None]
        if q.ndim != 2 or q.shape[0] != t.size:
            raise InvalidDemonstrationError(
                f"the configurations of {label} must be a numeric array of shape (T, n) with "
                f"T = {t.size} (one row per time); got shape {np.shape(self.configurations)}."
            )
        q = q.astype(np.float64)
        if not np.all(np.isfinite(q)):
            i = int(np.flatnonzero(~np.all(np.isfinite(q), axis=1))[0])
            raise InvalidDemonstrationError(
                f"the configurations of {label} must be finite; row {i} (time {t[i]!r}) is "
                f"{q[i].tolist()}."
            )
        if self.name is not None and not isinstance(self.name, str):
            raise InvalidDemonstrationError(
                f"the name of a Trajectory must be a str or None; got {self.name!r}."
            )
        t.flags.writeable = False
        q.flags.writeable = False
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "configurations", q)

    @property
    def n_samples(self) -> int:
        """Number of samples ``T``."""
        return int(self.times.size)

    @property
    def n_dims(self) -> int:
        """Configuration dimension ``n``."""
        return int(self.configurations.shape[1])

    @property
    def duration(self) -> float:
        """``times[-1] - times[0]``."""
        return float(self.times[-1] - self.times[0])

    def at(self, times: Any) -> np.ndarray:
        """Configurations at ``times`` (shape (m,)) by linear interpolation, shape (m, n).

        Times outside ``[times[0], times[-1]]`` are clamped to the first or last sample.
        """
        s = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if s.ndim != 1 or not np.all(np.isfinite(s)):
            raise InvalidDemonstrationError(
                f"interpolation times must be a finite 1-D array; got {times!r}."
            )
        cols = [np.interp(s, self.times, self.configurations[:, j]) for j in range(self.n_dims)]
        return np.stack(cols, axis=1)


# ---------------------------------------------------------------------------------- decisions
@dataclass(frozen=True, eq=False)
class Decision:
    """One demonstrated decision: an observation, its candidate actions and the one taken.

    Works for any :class:`hioc.Graph`: grid cells, intersections (actions = out-edges, i.e. road
    segments) or road segments as nodes (actions = the turns onto the next segments).

    Parameters
    ----------
    graph : Graph
        The low-dimensional MDP ``M`` (deterministic: an edge leads to its head).
    goal : int
        Goal node of the trip; ``J`` is the cost-to-go to it.
    node : int
        Current node ``s_t`` (where every action starts).
    actions : sequence
        The action set ``A_o``, non-empty. Each action ``phi(o, a)`` is an edge id or a 1-D
        sequence of edge ids forming a path that starts at ``node``. The goal is absorbing: an
        action may end at the goal but not pass through it (an action that reaches the goal
        before its last edge is refused, as its energy would count a path beyond the goal).
    chosen : int
        Index into ``actions`` of the demonstrated action ``a_t``.
    history : array of int, shape (h,), optional
        Nodes visited on this trip so far, ending with ``node`` (default ``[node]``). Value features
        read it (e.g. "has the driver already driven this segment on this trip?").
    info : dict, optional
        Anything else a user's value features need (not validated).

    Attributes
    ----------
    ends : array of int, shape (n_actions,)
        ``T(o, a)``, the node where every action ends.
    """

    graph: Graph
    goal: int
    node: int
    actions: tuple[np.ndarray, ...]
    chosen: int
    history: np.ndarray | None = None
    info: dict[str, Any] | None = None
    ends: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        g = self.graph
        if not isinstance(g, Graph):
            raise InvalidDemonstrationError(
                f"a Decision needs a hioc.Graph; got {type(g).__name__}."
            )
        goal = check_node_id(g, self.goal, "goal")
        node = check_node_id(g, self.node, "node")
        if node == goal:
            raise InvalidDemonstrationError(
                f"a Decision at the goal node {goal} has nothing to decide (the goal is "
                "absorbing); drop it or end the trip one step earlier."
            )
        if isinstance(self.actions, (int, np.integer)) or len(self.actions) == 0:
            raise InvalidDemonstrationError(
                f"the action set at node {node} is empty ({self.actions!r}); every decision needs "
                "at least one candidate action, e.g. the node's out-edges."
            )
        actions = tuple(_check_action(g, node, goal, a, i) for i, a in enumerate(self.actions))
        chosen = self.chosen
        if (
            isinstance(chosen, bool)
            or not isinstance(chosen, (int, np.integer))
            or not 0 <= chosen < len(actions)
        ):
            raise InvalidDemonstrationError(
                f"the demonstrated action index {chosen!r} at node {node} is not in the action set "
                f"of {len(actions)} actions (indices 0..{len(actions) - 1}); add the taken action "
                "to the candidates."
            )
        history = np.array([node]) if self.history is None else np.asarray(self.history)
        if (
            history.ndim != 1
            or history.size < 1
            or not np.issubdtype(history.dtype, np.integer)
            or history[-1] != node
        ):
            raise InvalidDemonstrationError(
                f"history must be a 1-D integer array of the nodes visited so far ending with the "
                f"current node {node}; got {history!r}."
            )
        if history.min() < 0 or history.max() >= g.n_nodes:
            raise InvalidDemonstrationError(
                f"history holds a node outside 0..{g.n_nodes - 1}: {history!r}."
            )
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "node", node)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "chosen", int(chosen))
        object.__setattr__(self, "history", history.astype(np.int64))
        ends = np.array([int(g.heads[a[-1]]) for a in actions], dtype=np.int64)
        object.__setattr__(self, "ends", ends)

    @classmethod
    def from_node_paths(
        cls,
        graph: Graph,
        goal: int,
        paths: Sequence[Sequence[int]],
        taken: Sequence[int] | int,
        *,
        history: Any = None,
        info: dict[str, Any] | None = None,
    ) -> Decision:
        """Build a decision from actions given as node sequences (all from the current node).

        Parameters
        ----------
        paths : sequence of node sequences
            Candidate actions ``phi(o, a)``, each of at least two nodes, all starting at one node.
        taken : node sequence or int
            The demonstrated action, as a node sequence equal to one of ``paths``, or its index.
        """
        if len(paths) == 0:
            raise InvalidDemonstrationError(
                "the action set is empty; give at least one candidate node path."
            )
        node_paths = [np.asarray(p, dtype=np.int64) for p in paths]
        starts = {int(p[0]) for p in node_paths if p.size}
        if len(starts) != 1 or any(p.size < 2 for p in node_paths):
            raise InvalidDemonstrationError(
                f"every candidate path needs at least two nodes and all must start at the same "
                f"node; got starts {sorted(starts)} and lengths {[p.size for p in node_paths]}."
            )
        actions = []
        for i, p in enumerate(node_paths):
            edges = graph.edge_ids(p[:-1], p[1:])
            if np.any(edges < 0):
                j = int(np.flatnonzero(edges < 0)[0])
                raise InvalidDemonstrationError(
                    f"candidate path {i} steps from node {int(p[j])} to node {int(p[j + 1])}, but "
                    "the graph has no such edge."
                )
            actions.append(edges)
        if isinstance(taken, (int, np.integer)) and not isinstance(taken, bool):
            chosen = int(taken)
        else:
            t = np.asarray(taken, dtype=np.int64)
            hits = [i for i, p in enumerate(node_paths) if p.shape == t.shape and np.all(p == t)]
            if not hits:
                raise InvalidDemonstrationError(
                    f"the demonstrated action {t.tolist()} is not in the action set "
                    f"{[p.tolist() for p in node_paths]}; add it to the candidate paths."
                )
            chosen = hits[0]
        return cls(graph, goal, starts.pop(), tuple(actions), chosen, history, info)

    @property
    def n_actions(self) -> int:
        """Number of candidate actions ``|A_o|``."""
        return len(self.actions)


def as_node_ids(value: Any, what: str) -> np.ndarray:
    """``np.asarray(value)``, with ragged nested lists refused as a bad demonstration."""
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise InvalidDemonstrationError(
            f"{what} must be a 1-D integer array of node ids; got {value!r}, which numpy cannot "
            f"read as one array ({exc})."
        ) from None


def check_node_id(graph: Graph, node: Any, name: str) -> int:
    """A node id from demonstration data (invalid ones raise InvalidDemonstrationError)."""
    return check_node(graph, node, name, InvalidDemonstrationError)


def _check_action(graph: Graph, node: int, goal: int, action: Any, i: int) -> np.ndarray:
    a = np.atleast_1d(np.asarray(action))
    if a.ndim != 1 or a.size == 0 or not np.issubdtype(a.dtype, np.integer):
        raise InvalidDemonstrationError(
            f"action {i} at node {node} must be an edge id or a non-empty 1-D sequence of edge "
            f"ids; got {action!r}."
        )
    if a.min() < 0 or a.max() >= graph.n_edges:
        raise InvalidDemonstrationError(
            f"action {i} at node {node} holds edge id outside 0..{graph.n_edges - 1}: {a.tolist()}."
        )
    tails = graph.tails[a]
    if tails[0] != node:
        raise InvalidDemonstrationError(
            f"action {i} starts with edge {int(a[0])} from node {int(tails[0])}, not from the "
            f"current node {node}."
        )
    if a.size > 1 and np.any(graph.heads[a[:-1]] != tails[1:]):
        raise InvalidDemonstrationError(
            f"action {i} at node {node} is not a path: its edges {a.tolist()} are not consecutive."
        )
    if a.size > 1 and np.any(graph.heads[a[:-1]] == goal):
        raise InvalidDemonstrationError(
            f"action {i} at node {node} (edges {a.tolist()}) passes through the goal {goal} before "
            "its end; the goal is absorbing, so the trip ends there: cut the action at the goal."
        )
    return a.astype(np.int64)
