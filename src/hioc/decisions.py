"""Many decisions (paper 000, Sec. 2.2) in flat arrays: :class:`DecisionArrays`.

One row per decision, one per candidate action, one per action edge: the form that value features
(:mod:`hioc.value_features`) and the Gibbs losses work on. Built from :class:`hioc.Decision`
records (:mod:`hioc.data`) or, vectorised, straight from node paths
(:meth:`DecisionArrays.from_paths`; one path as a list of records:
:func:`hioc.decisions_from_path`). The record validates its arrays
in ``__post_init__`` (:mod:`hioc._decision_checks`) and raises
:class:`hioc.InvalidDemonstrationError` (or :class:`hioc.NoPathError` when a demonstrated step
cannot reach its goal). Records derived from checked ones (:meth:`DecisionArrays.subset`, the
arrays :meth:`DecisionArrays.from_paths` builds from the paths it checked, the walks of a
sampler: :meth:`DecisionArrays.from_walks`) are not checked again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from hioc._decision_checks import check_consecutive, check_decision_arrays, concat_ranges
from hioc.data import Decision, as_node_ids, check_node_id
from hioc.errors import InvalidDemonstrationError, NoPathError
from hioc.graph import Graph

__all__ = ["DecisionArrays", "concat_ranges", "reaches"]


# ------------------------------------------------------------------------ decisions, flat
@dataclass(frozen=True, eq=False)
class DecisionArrays:
    """Many decisions in flat arrays: one row per decision, per candidate action, per action edge.

    Decision ``i`` stands at ``node[i]`` of graph ``graphs[graph_index[i]]`` on its way to
    ``goal[i]``; its candidate actions are ``offsets[i]:offsets[i + 1]`` in the per-action
    arrays, action ``a`` follows the edges ``edges[edge_offsets[a]:edge_offsets[a + 1]]`` and ends
    at ``ends[a]``; ``chosen[i]`` is the position of the demonstrated action within the decision's
    actions. The trip so far is ``history[history_start[i]:history_stop[i]]`` (ending with
    ``node[i]``): decisions of one trip share one stored path, so the storage stays linear in the
    trip lengths. ``trajectory[i]`` labels the trip (the decisions of one trip are consecutive).

    Build it with :meth:`from_paths` (vectorised; the actions are the out-edges that can reach
    the goal) or :meth:`from_decisions`. Every field is validated here, as strictly as
    :class:`Decision` validates one decision.

    Attributes
    ----------
    graphs : tuple of Graph
    graph_index, goal, node, chosen, trajectory : array of int, shape (M,)
    offsets : array of int, shape (M + 1,)
    edge_offsets : array of int, shape (A + 1,)
    edges : array of int, shape (L,)
    history : array of int, shape (H,)
    history_start, history_stop : array of int, shape (M,)
    info : tuple of (dict or None), length M, or None
    ends : array of int, shape (A,)
        ``T(o, a)`` of every action (derived).
    """

    graphs: tuple[Graph, ...]
    graph_index: np.ndarray
    goal: np.ndarray
    node: np.ndarray
    chosen: np.ndarray
    trajectory: np.ndarray
    offsets: np.ndarray
    edge_offsets: np.ndarray
    edges: np.ndarray
    history: np.ndarray
    history_start: np.ndarray
    history_stop: np.ndarray
    info: tuple[dict[str, Any] | None, ...] | None = None
    ends: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        check_decision_arrays(self)

    # -- constructors
    @classmethod
    def _unchecked(
        cls, graphs: tuple[Graph, ...], ends: Any, info: Any = None, **fields: Any
    ) -> DecisionArrays:
        """A record of fields that are valid by construction (derived from checked data).

        ``fields`` are the eleven integer arrays; nothing is checked, the arrays are only made
        read-only int64 (copied where they are not int64 already).
        """
        self = object.__new__(cls)
        object.__setattr__(self, "graphs", tuple(graphs))
        for name, value in (*fields.items(), ("ends", ends)):
            a = np.asarray(value, dtype=np.int64)
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        object.__setattr__(self, "info", None if info is None else tuple(info))
        return self

    @classmethod
    def from_walks(
        cls, graph: Graph, goal: int, walks: Sequence[Any], offsets: Any, edges: Any
    ) -> DecisionArrays:
        """One decision at the end of every walk among single out-edges, for samplers (unchecked).

        Decision ``i`` stands at the last node of ``walks[i]`` (its history) on its way to
        ``goal``; its candidate actions are the edges ``edges[offsets[i]:offsets[i + 1]]``, one
        action each, ``chosen`` is 0 and ``trajectory`` is ``i``. The fields are taken as they
        are: this is for library code that takes the candidates from the graph's out-edges of the
        walks' last nodes (:meth:`hioc.GibbsIOC.sample`), where checking every field at every
        step of every walk would cost more than the step. Records of user data come from the
        constructor or :meth:`from_paths`, which check every field.

        Parameters
        ----------
        graph : Graph
        goal : int
        walks : sequence of array of int, length K
            The node paths so far, none ending at ``goal``.
        offsets : array of int, shape (K + 1,)
            Non-decreasing from 0, no walk without a candidate.
        edges : array of int, shape (A,)
            Out-edges of the walks' last nodes (none leaving the goal).
        """
        hist = [np.asarray(w, dtype=np.int64) for w in walks]
        sizes = np.array([h.size for h in hist], dtype=np.int64)
        stops = np.cumsum(sizes)
        history = np.concatenate(hist)
        edges = np.array(edges, dtype=np.int64)
        k = len(hist)
        return cls._unchecked(
            (graph,),
            graph.heads[edges],
            graph_index=np.zeros(k, dtype=np.int64),
            goal=np.full(k, goal, dtype=np.int64),
            node=history[stops - 1],
            chosen=np.zeros(k, dtype=np.int64),
            trajectory=np.arange(k),
            offsets=np.array(offsets, dtype=np.int64),  # a copy: the caller's stays writable
            edge_offsets=np.arange(edges.size + 1),
            edges=edges,
            history=history,
            history_start=stops - sizes,
            history_stop=stops,
        )

    @classmethod
    def from_paths(
        cls,
        graph: Graph,
        paths: Sequence[Any],
        goals: Sequence[int] | None = None,
        *,
        trajectory: Any = None,
    ) -> DecisionArrays:
        """Every step of every node path as a decision among the out-edges that reach the goal.

        The same decisions as :func:`decisions_from_path` on each path, built for all paths at
        once: out-edges whose head cannot reach the goal are left out (their ``J`` is infinite).

        Parameters
        ----------
        graph : Graph
        paths : sequence of array of int, each shape (T_j + 1,), T_j >= 1
            Node paths (consecutive nodes joined by edges; revisits allowed).
        goals : sequence of int, optional
            Goal of every path (default: its last node).
        trajectory : array of int, shape (n_paths,), optional
            Label of every path (default ``0..n_paths - 1``).

        Raises
        ------
        NoPathError
            When the goal cannot be reached from the end of a demonstrated step.
        """
        if not isinstance(graph, Graph):
            raise InvalidDemonstrationError(f"from_paths needs a hioc.Graph; got {graph!r}.")
        if isinstance(paths, np.ndarray) and paths.ndim == 1:
            paths = [paths]
        if len(paths) == 0:
            raise InvalidDemonstrationError("no paths given; pass a non-empty list of node paths.")
        if goals is not None and len(goals) != len(paths):
            raise InvalidDemonstrationError(
                f"goals has {len(goals)} entries for {len(paths)} paths; give one goal per path."
            )
        labels = np.arange(len(paths)) if trajectory is None else np.asarray(trajectory)
        if labels.shape != (len(paths),) or not np.issubdtype(labels.dtype, np.integer):
            raise InvalidDemonstrationError(
                f"trajectory must be an int array with one label per path ({len(paths)}); got "
                f"{trajectory!r}."
            )
        nodes_list, goal_list = [], []
        for j, p in enumerate(paths):
            nodes = as_node_ids(p, f"path {j}")
            if nodes.ndim != 1 or nodes.size < 2 or not np.issubdtype(nodes.dtype, np.integer):
                raise InvalidDemonstrationError(
                    f"a path must be a 1-D integer array of at least two nodes; path {j} has "
                    f"shape {nodes.shape}."
                )
            nodes = nodes.astype(np.int64)
            if nodes.min() < 0 or nodes.max() >= graph.n_nodes:
                raise InvalidDemonstrationError(
                    f"path {j} holds a node outside 0..{graph.n_nodes - 1}."
                )
            goal = int(nodes[-1]) if goals is None else check_node_id(graph, goals[j], "goal")
            nodes_list.append(nodes)
            goal_list.append(np.full(nodes.size - 1, goal, dtype=np.int64))
        lengths = np.array([n.size for n in nodes_list], dtype=np.int64)
        history = np.concatenate(nodes_list)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        # Step t of path j: node history[starts[j] + t], t = 0..T_j - 1.
        steps = lengths - 1
        pos = concat_ranges(starts, starts + steps)
        node, nxt = history[pos], history[pos + 1]
        goal = np.concatenate(goal_list)
        path_of = np.repeat(np.arange(len(paths)), steps)
        taken = graph.edge_ids(node, nxt)
        if np.any(taken < 0):
            k = int(np.flatnonzero(taken < 0)[0])
            t = int(pos[k] - starts[path_of[k]])
            where = f"path step {t}" if len(paths) == 1 else f"step {t} of path {path_of[k]}"
            raise InvalidDemonstrationError(
                f"{where} goes from node {int(node[k])} to node {int(nxt[k])}, but the graph has "
                "no such edge, so the demonstrated action is not in the action set (the out-edges "
                f"of node {int(node[k])}). Fix the path or project it onto the graph first."
            )
        at_goal = np.flatnonzero(node == goal)
        if at_goal.size:
            k = int(at_goal[0])
            raise InvalidDemonstrationError(
                f"path {int(path_of[k])} passes through its goal {int(goal[k])} at step "
                f"{int(pos[k] - starts[path_of[k]])} before its end; the goal is absorbing, so "
                "cut the path at its first arrival."
            )
        lo, hi = graph.indptr[node], graph.indptr[node + 1]
        cand = concat_ranges(lo, hi)
        cand_step = np.repeat(np.arange(node.size), hi - lo)
        ok = np.ones(cand.size, dtype=bool)
        heads = graph.heads[cand]
        for g in np.unique(goal):
            sel = np.flatnonzero(goal[cand_step] == g)
            ok[sel] = reaches(graph, int(g), heads[sel])
        chosen_flat = np.concatenate([[0], np.cumsum(hi - lo)[:-1]]) + (taken - lo)
        dead = np.flatnonzero(~ok[chosen_flat])
        if dead.size:
            k = int(dead[0])
            t = int(pos[k] - starts[path_of[k]])
            where = f"path step {t}" if len(paths) == 1 else f"step {t} of path {path_of[k]}"
            raise NoPathError(
                f"the goal {int(goal[k])} cannot be reached from node {int(nxt[k])}, where the "
                f"demonstrated action of {where} (edge {int(taken[k])}, from node "
                f"{int(node[k])}) ends, so the demonstration has probability zero; end the path "
                "at its goal (goal=None uses the last node), pass the goal it reaches, or "
                f"connect node {int(nxt[k])} to the goal."
            )
        kept = np.bincount(cand_step, weights=ok, minlength=node.size).astype(np.int64)
        before = np.cumsum(ok) - ok  # kept candidates before each one
        offsets = np.concatenate([[0], np.cumsum(kept)])
        chosen = before[chosen_flat] - offsets[:-1]
        edges = cand[ok]
        traj = labels.astype(np.int64)[path_of]
        check_consecutive(traj)  # the one check the paths' own checks leave to do
        return cls._unchecked(
            (graph,),
            graph.heads[edges],
            graph_index=np.zeros(node.size, dtype=np.int64),
            goal=goal,
            node=node,
            chosen=chosen,
            trajectory=traj,
            offsets=offsets,
            edge_offsets=np.arange(edges.size + 1),
            edges=edges,
            history=history,
            history_start=starts[path_of],
            history_stop=pos + 1,
        )

    @classmethod
    def from_decisions(cls, trajectories: Sequence[Sequence[Decision]]) -> DecisionArrays:
        """Flatten decisions, given as one sequence per trajectory (labelled ``0..n - 1``)."""
        graphs: list[Graph] = []
        index_of: dict[int, int] = {}
        cols: dict[str, list[Any]] = {
            k: [] for k in "graph goal node chosen traj n_act edges n_edges history".split()
        }
        infos: list[dict[str, Any] | None] = []
        for t, decs in enumerate(trajectories):
            for dec in decs:
                if not isinstance(dec, Decision):
                    raise InvalidDemonstrationError(
                        f"an item of trajectory {t} is a {type(dec).__name__}, not a Decision."
                    )
                if id(dec.graph) not in index_of:
                    index_of[id(dec.graph)] = len(graphs)
                    graphs.append(dec.graph)
                cols["graph"].append(index_of[id(dec.graph)])
                cols["goal"].append(dec.goal)
                cols["node"].append(dec.node)
                cols["chosen"].append(dec.chosen)
                cols["traj"].append(t)
                cols["n_act"].append(dec.n_actions)
                cols["edges"].extend(dec.actions)
                cols["n_edges"].extend(a.size for a in dec.actions)
                cols["history"].append(dec.history)
                infos.append(dec.info)
        if not cols["node"]:
            raise InvalidDemonstrationError("no decisions given; pass at least one Decision.")
        hist_len = np.array([h.size for h in cols["history"]], dtype=np.int64)
        hist_stop = np.cumsum(hist_len)
        return cls(
            graphs=tuple(graphs),
            graph_index=np.array(cols["graph"], dtype=np.int64),
            goal=np.array(cols["goal"], dtype=np.int64),
            node=np.array(cols["node"], dtype=np.int64),
            chosen=np.array(cols["chosen"], dtype=np.int64),
            trajectory=np.array(cols["traj"], dtype=np.int64),
            offsets=np.concatenate([[0], np.cumsum(cols["n_act"])]).astype(np.int64),
            edge_offsets=np.concatenate([[0], np.cumsum(cols["n_edges"])]).astype(np.int64),
            edges=np.concatenate(cols["edges"]).astype(np.int64),
            history=np.concatenate(cols["history"]).astype(np.int64),
            history_start=hist_stop - hist_len,
            history_stop=hist_stop,
            info=None if all(i is None for i in infos) else tuple(infos),
        )

    # -- views
    @property
    def n_decisions(self) -> int:
        """Number of decisions ``M``."""
        return int(self.node.size)

    @property
    def n_actions(self) -> np.ndarray:
        """Number of candidate actions of every decision, shape (M,)."""
        return np.diff(self.offsets)

    @property
    def n_actions_total(self) -> int:
        """Number of candidate actions over all decisions, ``A``."""
        return int(self.offsets[-1])

    @property
    def n_trajectories(self) -> int:
        """Number of distinct trajectory labels."""
        return int(np.unique(self.trajectory).size)

    @cached_property
    def action_decision(self) -> np.ndarray:
        """The decision of every action, shape (A,)."""
        return np.repeat(np.arange(self.n_decisions), self.n_actions)

    @property
    def chosen_action(self) -> np.ndarray:
        """Flat index (into the per-action arrays) of every demonstrated action, shape (M,)."""
        return self.offsets[:-1] + self.chosen

    @property
    def chosen_edge(self) -> np.ndarray:
        """First edge of every demonstrated action, shape (M,) (the edge taken, for out-edges)."""
        return self.edges[self.edge_offsets[self.chosen_action]]

    @property
    def action_lengths(self) -> np.ndarray:
        """Number of edges of every action, shape (A,)."""
        return np.diff(self.edge_offsets)

    def graph_of(self, i: int) -> Graph:
        """The graph of decision ``i``."""
        return self.graphs[int(self.graph_index[i])]

    def histories(self) -> list[np.ndarray]:
        """The history of every decision, a list of M (h_i,) arrays (views)."""
        return [
            self.history[a:b] for a, b in zip(self.history_start, self.history_stop, strict=True)
        ]

    def decision(self, i: int) -> Decision:
        """Decision ``i`` as a :class:`Decision` record."""
        lo, hi = int(self.offsets[i]), int(self.offsets[i + 1])
        eo = self.edge_offsets
        actions = tuple(self.edges[eo[a] : eo[a + 1]] for a in range(lo, hi))
        return Decision(
            self.graph_of(i),
            int(self.goal[i]),
            int(self.node[i]),
            actions,
            int(self.chosen[i]),
            self.history[self.history_start[i] : self.history_stop[i]],
            None if self.info is None else self.info[i],
        )

    @cached_property
    def decisions(self) -> list[Decision]:
        """Every decision as a :class:`Decision` (built once, on first use)."""
        return [self.decision(i) for i in range(self.n_decisions)]

    def subset(self, mask: Any) -> DecisionArrays:
        """The decisions where ``mask`` (M,) is True (or the given decision indices, in order).

        Trajectory labels and the stored histories are kept, so a subset's decisions still see
        the whole trip so far.
        """
        mask = np.asarray(mask)
        if mask.dtype == bool:
            if mask.shape != (self.n_decisions,):
                raise InvalidDemonstrationError(
                    f"mask must have shape ({self.n_decisions},); got {mask.shape}."
                )
            idx = np.flatnonzero(mask)
        else:
            idx = mask.astype(np.int64).ravel()
        if idx.size == 0:
            raise InvalidDemonstrationError("the subset keeps no decisions; keep at least one.")
        acts = concat_ranges(self.offsets[idx], self.offsets[idx + 1])
        elen = self.action_lengths[acts]
        fields = {
            "graph_index": self.graph_index[idx],
            "goal": self.goal[idx],
            "node": self.node[idx],
            "chosen": self.chosen[idx],
            "trajectory": self.trajectory[idx],
            "offsets": np.concatenate([[0], np.cumsum(self.n_actions[idx])]),
            "edge_offsets": np.concatenate([[0], np.cumsum(elen)]),
            "edges": self.edges[
                concat_ranges(self.edge_offsets[acts], self.edge_offsets[acts + 1])
            ],
            "history": self.history,
            "history_start": self.history_start[idx],
            "history_stop": self.history_stop[idx],
        }
        info = None if self.info is None else tuple(self.info[i] for i in idx)
        if mask.dtype == bool:  # decisions kept in order: valid by construction
            return DecisionArrays._unchecked(self.graphs, self.ends[acts], info, **fields)
        return DecisionArrays(graphs=self.graphs, info=info, **fields)  # any order: check it

    def on_graph(self, graph: Graph) -> DecisionArrays:
        """The same decisions on ``graph``, a graph with the same nodes and edges (other features).

        Only for a single-graph record (e.g. from :meth:`from_paths`).
        """
        old = self.graphs[0]
        if len(self.graphs) != 1 or not (
            isinstance(graph, Graph)
            and graph.n_nodes == old.n_nodes
            and np.array_equal(graph.indptr, old.indptr)
            and np.array_equal(graph.heads, old.heads)
        ):
            raise InvalidDemonstrationError(
                "on_graph needs a single-graph DecisionArrays and a graph with the same nodes and "
                "edges in the same order (e.g. graph.with_features(...)); rebuild the decisions "
                "with DecisionArrays.from_paths otherwise."
            )
        return DecisionArrays._unchecked(
            (graph,),
            self.ends,
            self.info,
            graph_index=self.graph_index,
            goal=self.goal,
            node=self.node,
            chosen=self.chosen,
            trajectory=self.trajectory,
            offsets=self.offsets,
            edge_offsets=self.edge_offsets,
            edges=self.edges,
            history=self.history,
            history_start=self.history_start,
            history_stop=self.history_stop,
        )


# -------------------------------------------------------------------------------- helpers
def reaches(graph: Graph, goal: int, nodes: np.ndarray) -> np.ndarray:
    """Bool array, shape of ``nodes``: which of ``nodes`` can reach ``goal`` along edges.

    Nodes in the goal's strongly connected component (:attr:`Graph.strong_components`, computed
    once per graph) reach it with no search; only when some node lies outside it does
    :meth:`Graph.reaching` search from the goal.
    """
    nodes = np.asarray(nodes, dtype=np.int64)
    comp = graph.strong_components
    same = comp[nodes] == comp[goal]
    if np.all(same):
        return same
    return graph.reaching(int(goal))[nodes]
