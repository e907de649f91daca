"""Gibbs IOC and inverse optimal heuristic control (IOHC), paper 000 (Ratliff, Ziebart et al. 2009).

The model is a Gibbs (softmax) policy over a small set of candidate actions at every decision:

    p(a | o) = exp(-E~(o, a)) / sum_{a' in A_o} exp(-E~(o, a'))                          (Eq. 1, 2)

    E~(o, a) = w_v . f_v(o, a)  +  w_c . F*(o, a)
             = w_v . f_v(o, a)  +  C(o, a) + J(T(o, a))

* ``phi(o, a)`` is the action as a short path of edges starting at the current node; ``C(o, a)`` is
  its cost and ``T(o, a)`` the node where it ends (Sec. 2.2);
* ``J`` is the **hard** cost-to-go to the goal (Dijkstra on edge costs ``w_c . f_c``), not a soft
  value;
* ``F*(o, a)`` is the cost-feature count along ``phi(o, a)`` and then along the shortest path from
  its end, so that ``w_c . F*(o, a) = C(o, a) + J(T(o, a))``;
* ``f_v(o, a)`` are value features (behavioural-cloning features of the observation, which may hold
  the history of the trip, and the action); see :mod:`hioc.value_features`. With ``w_v = 0`` the
  model is the (generalised) Gibbs IOC model of Eq. 1.

Learning minimises the negative log-likelihood of the demonstrated decisions (Eq. 3)

    l(w) = sum_t [ E~(o_t, a_t) + log sum_a exp(-E~(o_t, a)) ] + lambda / 2 ||w||^2,

whose (sub)gradient is ``sum_t G(o_t, a_t) - E_p[G(o_t, a)]`` with ``G = (f_v; F*)``. The parameter
vector is ``w = (w_v; w_c)`` in that order (value weights first, as in the paper); for a plain Gibbs
model ``w_v`` is empty and ``w = w_c``.

Nothing here materialises ``F*`` per action: energies need only ``J`` at the action ends, and the
gradient's cost part ``sum_a beta_a F*(o, a)`` is assembled by pushing the coefficients ``beta_a``
from the action ends down the shortest-path tree to the goal, which gives edge visit counts and
then one ``graph.feature_counts`` per (graph, goal). One Dijkstra per distinct (graph, goal) and
evaluation, whatever the number of decisions and actions; this stays cheap with per-edge
"unique cost" features (d in the hundreds of thousands).

Convex surrogates of Sec. 4, each a ``(loss, grad)`` function of the same ``w``:

* :func:`perceptron_loss`, ``h(w) = sum_i C(xi_i) - min_xi C(xi)`` (Eq. 6), a convex lower bound;
* :func:`expert_augmentation_loss` (Sec. 4.2), the expert's energy replaced by the cost of the rest
  of its own trajectory: a convex upper bound of ``l``;
* :func:`soft_backup_loss` (Algorithm 2, Theorem 4.1), the expert's ``J`` replaced by soft backups
  along its trajectory. **Note on Eq. 9.** The paper states ``h <= l <= l~ <= h + |xi| log |A|``.
  Because the soft backup lowers the energy of the expert's action (``J~ <= J``), the modified
  policy gives the expert's actions *more* probability, and in fact ``h <= l~ <= l <= h + |xi| log
  |A|``: the soft-backup objective is a convex *lower* bound that lies between the perceptron and
  the NLL. The tests check the ordering that holds (and show that ``l <= l~`` fails on random
  instances).

The bounds of Theorem 3.2 and Eq. 9 need complete action sets (every action set holds a first step
of a shortest path, as with :func:`decisions_from_path`'s out-edges); the surrogates need
trajectories that are chains of decisions ending at the goal.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components, dijkstra

from hioc._io import load_model, save_model
from hioc._validation import check_choice, check_param
from hioc.errors import (
    HiocError,
    InvalidDemonstrationError,
    InvalidParameterError,
    NoPathError,
    NotFittedError,
)
from hioc.graph import Demonstration, Graph
from hioc.optim import OptimizeResult, exponentiated_gradient, lbfgs
from hioc.planning import check_costs, check_node, cost_to_go
from hioc.value_features import ValueFeatures, value_features_from_config

__all__ = [
    "Decision",
    "DecisionSet",
    "GibbsIOC",
    "decisions_from_path",
    "expert_augmentation_loss",
    "gibbs_nll",
    "gibbs_policy",
    "optimal_feature_counts",
    "perceptron_loss",
    "soft_backup_loss",
]


# ------------------------------------------------------------------------------------ data model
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
        goal = _node_id(g, self.goal, "goal")
        node = _node_id(g, self.node, "node")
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


def decisions_from_path(
    graph: Graph, nodes: Any, goal: int | None = None, *, info: dict[str, Any] | None = None
) -> list[Decision]:
    """Turn a demonstrated node path into decisions whose actions are the out-edges (Eq. 1).

    Out-edges whose head cannot reach the goal (a one-way dead end) are left out of the action
    set: there ``J = inf``, so the Gibbs policy gives them probability 0 anyway. ``chosen`` indexes
    the remaining actions.

    Parameters
    ----------
    graph : Graph
    nodes : array of int, shape (T + 1,)
        The path; consecutive nodes must be joined by edges. It may revisit nodes.
    goal : int, optional
        Goal of the trip (default: the last node). A path that does not end at its goal gives
        decisions that :func:`gibbs_nll` accepts but the trajectory surrogates refuse.

    Returns
    -------
    list of Decision, length T (one per step; ``history`` is the path up to each step).

    Raises
    ------
    NoPathError
        When the goal cannot be reached from the end of a demonstrated step (that step, and so
        the demonstration, would have probability zero).
    """
    nodes = np.asarray(nodes)
    if nodes.ndim != 1 or nodes.size < 2 or not np.issubdtype(nodes.dtype, np.integer):
        raise InvalidDemonstrationError(
            f"a path must be a 1-D integer array of at least two nodes; got shape {nodes.shape}."
        )
    nodes = nodes.astype(np.int64)
    goal = int(nodes[-1]) if goal is None else _node_id(graph, goal, "goal")
    if nodes.min() < 0 or nodes.max() >= graph.n_nodes:
        raise InvalidDemonstrationError(f"the path holds a node outside 0..{graph.n_nodes - 1}.")
    edges = graph.edge_ids(nodes[:-1], nodes[1:])
    reach = _reaches_goal(graph, goal)
    out = []
    for t in range(nodes.size - 1):
        u = int(nodes[t])
        if edges[t] < 0:
            raise InvalidDemonstrationError(
                f"path step {t} goes from node {u} to node {int(nodes[t + 1])}, but the graph has "
                "no such edge, so the demonstrated action is not in the action set (the out-edges "
                f"of node {u}). Fix the path or project it onto the graph first."
            )
        lo, hi = int(graph.indptr[u]), int(graph.indptr[u + 1])
        cand = np.arange(lo, hi)
        ok = reach(graph.heads[cand])
        chosen = int(edges[t]) - lo
        if not ok[chosen]:
            raise NoPathError(
                f"the goal {goal} cannot be reached from node {int(nodes[t + 1])}, where the "
                f"demonstrated action of path step {t} (edge {int(edges[t])}, from node {u}) "
                "ends, so the demonstration has probability zero; end the path at its goal "
                "(goal=None uses the last node), pass the goal it reaches, or connect node "
                f"{int(nodes[t + 1])} to the goal."
            )
        actions = tuple(np.array([e]) for e in cand[ok])
        chosen = int(np.count_nonzero(ok[:chosen]))
        out.append(Decision(graph, goal, u, actions, chosen, nodes[: t + 1], info))
    return out


# Strongly connected components of every graph seen (weakly keyed, so graphs are not kept alive):
# an out-edge whose head shares the goal's component reaches the goal with no search.
_COMPONENTS: weakref.WeakKeyDictionary[Graph, np.ndarray] = weakref.WeakKeyDictionary()


def _reaches_goal(graph: Graph, goal: int) -> Any:
    """A function ``nodes -> bool array``: which of ``nodes`` can reach ``goal`` along edges.

    Heads in the goal's strongly connected component reach it (one component labelling per graph,
    cached); only if some queried node lies outside it does a breadth-first search from the goal
    on the reversed graph run (once per call of this function).
    """
    labels = _COMPONENTS.get(graph)
    if labels is None:
        adj = sp.csr_matrix(
            (np.ones(graph.n_edges, dtype=np.int8), graph.heads, graph.indptr),
            shape=(graph.n_nodes,) * 2,
        )
        labels = connected_components(adj, directed=True, connection="strong")[1]
        _COMPONENTS[graph] = labels
    goal_label = labels[goal]
    mask: list[np.ndarray] = []

    def query(nodes: np.ndarray) -> np.ndarray:
        same = labels[nodes] == goal_label
        if np.all(same):
            return same
        if not mask:
            mask.append(_reach_mask(graph, goal))
        return mask[0][nodes]

    return query


def _reach_mask(graph: Graph, goal: int) -> np.ndarray:
    """Bool (N,): the nodes from which ``goal`` can be reached (BFS on the reversed graph)."""
    rev_indptr, _, rev_tails = graph.reverse
    adj = sp.csr_matrix(
        (np.ones(graph.n_edges, dtype=np.int8), rev_tails, rev_indptr), shape=(graph.n_nodes,) * 2
    )
    reach = np.zeros(graph.n_nodes, dtype=bool)
    reach[breadth_first_order(adj, goal, directed=True, return_predecessors=False)] = True
    return reach


def _node_id(graph: Graph, node: Any, name: str) -> int:
    """A node id from decision data: invalid ones are bad demonstrations."""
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


# ------------------------------------------------------------------------------ compiled data set
class DecisionSet:
    """Demonstrations compiled into flat arrays for fast evaluation of Eq. 1-3 and Sec. 4.

    Build it once; every loss takes it with a weight vector ``w = (w_v; w_c)``.

    Parameters
    ----------
    trajectories : sequence
        Each item is a :class:`hioc.Demonstration` (its decisions are the out-edges at every step),
        a sequence of :class:`Decision` in the order taken (one trip), or a single
        :class:`Decision`.
    value_features : ValueFeatures, optional
        Value features ``f_v(o, a)`` (Eq. 2), evaluated once here; ``None`` for plain Gibbs IOC.

    Attributes
    ----------
    decisions : list of Decision, length n_decisions
    n_value_features : int
        ``k``, the length of ``w_v``.
    n_cost_features : int
        ``d``, the length of ``w_c`` (the graphs' feature count).
    offsets : array of int, shape (n_decisions + 1,)
        The actions of decision ``i`` are ``offsets[i]:offsets[i + 1]`` in the flat action arrays.
    chosen : array of int, shape (n_decisions,)
        Flat index of every demonstrated action.
    value_matrix : array of float, shape (n_actions_total, k)
        ``f_v(o, a)`` of every action.
    trajectory : array of int, shape (n_decisions,)
        Trajectory index of every decision.

    Notes
    -----
    Every evaluation runs one Dijkstra per distinct (graph, goal), bounded by a distance limit
    learnt from the previous evaluation on this set (1.5 times the largest cost-to-go it needed);
    when a needed node lies beyond the limit, the limit widens and the search reruns, so results
    never depend on the cache. Reuse one ``DecisionSet`` across calls (``GibbsIOC.fit`` accepts one)
    to benefit from it.
    """

    def __init__(self, trajectories: Any, value_features: ValueFeatures | None = None) -> None:
        if isinstance(trajectories, (Demonstration, Decision)) or not isinstance(
            trajectories, Sequence
        ):
            trajectories = [trajectories]
        if len(trajectories) == 0:
            raise InvalidDemonstrationError(
                "no demonstrations given; pass a non-empty list of Demonstrations or of decision "
                "sequences."
            )
        decisions: list[Decision] = []
        traj_of: list[int] = []
        for i, item in enumerate(trajectories):
            if isinstance(item, Demonstration):
                items: Sequence[Any] = decisions_from_path(item.graph, item.nodes)
            elif isinstance(item, Decision):
                items = [item]
            elif isinstance(item, Sequence) and not isinstance(item, str):
                items = item
            else:
                raise InvalidDemonstrationError(
                    f"trajectory {i} is a {type(item).__name__}; give a hioc.Demonstration, a "
                    "Decision or a sequence of Decisions."
                )
            if len(items) == 0:
                raise InvalidDemonstrationError(f"trajectory {i} holds no decisions.")
            for j, dec in enumerate(items):
                if not isinstance(dec, Decision):
                    raise InvalidDemonstrationError(
                        f"item {j} of trajectory {i} is a {type(dec).__name__}, not a Decision."
                    )
                decisions.append(dec)
                traj_of.append(i)
        self.decisions = decisions
        self.n_trajectories = len(trajectories)
        self.trajectory = np.asarray(traj_of, dtype=np.int64)
        d = decisions[0].graph.n_features
        for dec in decisions:
            if dec.graph.n_features != d:
                raise InvalidDemonstrationError(
                    f"all graphs must share one cost-feature space; got {d} and "
                    f"{dec.graph.n_features} features."
                )
        self.n_cost_features = int(d)
        self.value_features = value_features
        n_dec = len(decisions)
        sizes = np.array([dec.n_actions for dec in decisions], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.n_actions_total = int(self.offsets[-1])
        self.action_decision = np.repeat(np.arange(n_dec), sizes)
        self.chosen = self.offsets[:-1] + np.array([dec.chosen for dec in decisions])
        self.ends = np.concatenate([dec.ends for dec in decisions])
        self.nodes = np.array([dec.node for dec in decisions], dtype=np.int64)
        self.log_n_actions = np.log(sizes.astype(np.float64))

        # Groups: one Dijkstra per distinct (graph, goal) and evaluation.
        keys: dict[tuple[int, int], int] = {}
        self._groups: list[tuple[Graph, int]] = []
        group_of = np.empty(n_dec, dtype=np.int64)
        for i, dec in enumerate(decisions):
            key = (id(dec.graph), dec.goal)
            if key not in keys:
                keys[key] = len(self._groups)
                self._groups.append((dec.graph, dec.goal))
            group_of[i] = keys[key]
        self.group = group_of
        n_groups = len(self._groups)
        act_group = group_of[self.action_decision]
        self._group_actions = _split_by(act_group, n_groups)
        self._group_decisions = _split_by(group_of, n_groups)
        # Edges of every action, flattened, with their owning action.
        lengths = np.array([a.size for dec in decisions for a in dec.actions], dtype=np.int64)
        self._action_edges = np.concatenate([a for dec in decisions for a in dec.actions])
        self._edge_owner = np.repeat(np.arange(self.n_actions_total), lengths)
        owner_group = self.group[self.action_decision[self._edge_owner]]
        self._group_edges = _split_by(owner_group, n_groups)
        # Nodes whose cost-to-go is needed: action ends and decision nodes, per (graph, goal).
        self._group_query = [
            np.unique(np.concatenate([self.ends[a], self.nodes[d]]))
            for a, d in zip(self._group_actions, self._group_decisions, strict=True)
        ]
        self._limits = [np.inf] * len(self._groups)  # Dijkstra distance limits, learnt per call
        self._check_reachable()
        self._value_matrix(value_features)
        self._chains()

    # -- construction helpers
    def _check_reachable(self) -> None:
        for g, (graph, goal) in enumerate(self._groups):
            acts = self._group_actions[g]
            reach = _reaches_goal(graph, goal)
            bad = acts[~reach(self.ends[acts])]
            if bad.size:
                a = int(bad[0])
                i = int(self.action_decision[a])
                raise NoPathError(
                    f"the goal {goal} cannot be reached from node {int(self.ends[a])}, where "
                    f"action {a - int(self.offsets[i])} of decision {i} (trajectory "
                    f"{int(self.trajectory[i])}, at node {int(self.nodes[i])}) ends; drop that "
                    "action from the action set or connect its end to the goal."
                )

    def _value_matrix(self, vf: ValueFeatures | None) -> None:
        if vf is None:
            self.n_value_features = 0
            self.value_matrix = np.zeros((self.n_actions_total, 0))
            return
        if not isinstance(vf, ValueFeatures):
            raise InvalidParameterError(
                f"value_features must be a hioc.value_features.ValueFeatures (e.g. "
                f"FunctionValueFeatures(fn, n_features)); got {type(vf).__name__}."
            )
        k = int(vf.n_features)
        rows = []
        for i, dec in enumerate(self.decisions):
            raw = vf(dec)
            f = np.asarray(raw, dtype=np.float64)
            if f.shape != (dec.n_actions, k):
                raise InvalidParameterError(
                    f"value features of decision {i} (trajectory {int(self.trajectory[i])}, node "
                    f"{dec.node}) have shape {f.shape}; expected (n_actions, n_features) = "
                    f"({dec.n_actions}, {k}). Return one row per candidate action."
                )
            if not np.all(np.isfinite(f)):
                raise InvalidParameterError(
                    f"value features of decision {i} (trajectory {int(self.trajectory[i])}, node "
                    f"{dec.node}) hold non-finite values {f[~np.isfinite(f)][:3].tolist()}; value "
                    "features must be finite."
                )
            rows.append(f)
        self.n_value_features = k
        self.value_matrix = np.concatenate(rows, axis=0)

    def _chains(self) -> None:
        """Mark trajectories that are chains ending at the goal (the Sec. 4 surrogates need it)."""
        n_dec = len(self.decisions)
        self.chain_ok = np.ones(self.n_trajectories, dtype=bool)
        self._chain_reason: dict[int, str] = {}
        last = np.ones(n_dec, dtype=bool)
        last[:-1] = self.trajectory[1:] != self.trajectory[:-1]
        first = np.ones(n_dec, dtype=bool)
        first[1:] = self.trajectory[1:] != self.trajectory[:-1]
        self.is_first, self.is_last = first, last
        chosen_end = self.ends[self.chosen]
        for i, dec in enumerate(self.decisions):
            t = int(self.trajectory[i])
            if not self.chain_ok[t]:
                continue
            if last[i]:
                if chosen_end[i] != dec.goal:
                    self.chain_ok[t] = False
                    self._chain_reason[t] = (
                        f"its last decision's action ends at node {int(chosen_end[i])}, not at the "
                        f"goal {dec.goal}"
                    )
            else:
                nxt = self.decisions[i + 1]
                if nxt.graph is not dec.graph or nxt.goal != dec.goal or nxt.node != chosen_end[i]:
                    self.chain_ok[t] = False
                    self._chain_reason[t] = (
                        f"decision {i} ends at node {int(chosen_end[i])} but the next decision "
                        f"starts at node {nxt.node} (or changes graph or goal)"
                    )
        # Steps to the end of the trajectory: 0 for the last decision.
        idx = np.arange(n_dec)
        last_idx = np.flatnonzero(last)
        self.steps_to_end = last_idx[np.searchsorted(last_idx, idx)] - idx
        first_idx = np.flatnonzero(first)
        self.first_of = first_idx[np.searchsorted(first_idx, idx, side="right") - 1]

    def require_chains(self, what: str) -> None:
        """Raise InvalidDemonstrationError unless every trajectory is a chain ending at its goal."""
        if not np.all(self.chain_ok):
            t = int(np.flatnonzero(~self.chain_ok)[0])
            raise InvalidDemonstrationError(
                f"{what} needs every trajectory to be a chain of decisions that ends at its goal, "
                f"but trajectory {t} is not: {self._chain_reason[t]}. Give whole trips (e.g. "
                "hioc.Demonstration objects) or use gibbs_nll, which treats decisions "
                "independently."
            )

    # -- accessors
    @property
    def n_decisions(self) -> int:
        """Number of decisions (observation-action pairs)."""
        return len(self.decisions)

    @property
    def n_weights(self) -> int:
        """Length of ``w = (w_v; w_c)``: ``k + d``."""
        return self.n_value_features + self.n_cost_features

    def split_weights(self, w: Any) -> tuple[np.ndarray, np.ndarray]:
        """Validate ``w`` (k + d,) and split it into ``(w_v (k,), w_c (d,))``."""
        w = np.asarray(w, dtype=np.float64)
        if w.shape != (self.n_weights,) or not np.all(np.isfinite(w)):
            raise InvalidParameterError(
                f"w must be a finite array of shape ({self.n_weights},) = (k value weights + d "
                f"cost weights) = ({self.n_value_features} + {self.n_cost_features}); got shape "
                f"{w.shape}"
                + (" with non-finite entries." if w.shape == (self.n_weights,) else ".")
            )
        k = self.n_value_features
        return w[:k], w[k:]

    def split(self, flat: np.ndarray) -> list[np.ndarray]:
        """Split a flat per-action array (n_actions_total, ...) into one array per decision."""
        return np.split(flat, self.offsets[1:-1])

    # -- evaluation
    def _evaluate(self, wc: np.ndarray) -> _Evaluation:
        """``C(o, a)``, ``J(T(o, a))`` and ``J(s_t)`` of every action and decision.

        One Dijkstra per (graph, goal) on the reversed graph, bounded by a distance limit learnt
        from the previous evaluation (nodes beyond it are not needed; if one is, the limit grows
        and the search reruns, so the values are exact). Keeps only the union of the shortest paths
        from the queried nodes (:class:`_PathUnion`), not whole trees.
        """
        graph_costs: dict[int, tuple[np.ndarray, sp.csr_matrix]] = {}
        unions: list[_PathUnion] = []
        end_value = np.empty(self.n_actions_total)
        node_value = np.empty(self.n_decisions)
        for g, (graph, goal) in enumerate(self._groups):
            if id(graph) not in graph_costs:
                costs = check_costs(graph, graph.edge_costs(wc))
                graph_costs[id(graph)] = (costs, graph.reverse_adjacency(costs))
            _, adj = graph_costs[id(graph)]
            query = self._group_query[g]
            limit = self._limits[g]
            for retry in range(4):
                values, pred = dijkstra(
                    adj, directed=True, indices=goal, return_predecessors=True, limit=limit
                )
                jq = values[query]
                if np.all(np.isfinite(jq)) or not np.isfinite(limit):
                    break
                limit = 4.0 * limit + 1.0 if retry < 2 else np.inf  # too tight: widen
            # Next evaluation: a margin over this one's largest needed value.
            self._limits[g] = 1.5 * float(jq.max()) + 1e-9
            acts, decs = self._group_actions[g], self._group_decisions[g]
            end_value[acts] = values[self.ends[acts]]
            node_value[decs] = values[self.nodes[decs]]
            unions.append(_PathUnion.build(graph, goal, pred, query))
        # C(o, a): sum of edge costs along every action (edges grouped by owner).
        per_edge = np.empty(self._action_edges.size)
        for g, (graph, _goal) in enumerate(self._groups):
            sel = self._group_edges[g]
            per_edge[sel] = graph_costs[id(graph)][0][self._action_edges[sel]]
        action_cost = np.bincount(
            self._edge_owner, weights=per_edge, minlength=self.n_actions_total
        )
        return _Evaluation(unions, action_cost, end_value, node_value)

    def _cost_gradient(
        self,
        ev: _Evaluation,
        c_phi: np.ndarray,
        c_tree: np.ndarray,
        node_mass: np.ndarray | None = None,
    ) -> np.ndarray:
        """Cost gradient ``sum_a c_phi_a F(phi_a) + c_tree_a F_path(T_a) + sum_i m_i F_path(s_i)``.

        ``F_path(s)`` is the feature count of the shortest path from ``s`` to the goal. The
        coefficients are pushed from the nodes down the tree to the goal, giving edge visit
        counts, summed over the goals of one graph, then one ``feature_counts`` per graph.
        """
        visits_of: dict[int, tuple[Graph, np.ndarray]] = {}
        for g, (graph, _goal) in enumerate(self._groups):
            if id(graph) not in visits_of:
                visits_of[id(graph)] = (graph, np.zeros(graph.n_edges))
            visits = visits_of[id(graph)][1]
            acts = self._group_actions[g]
            pu = ev.unions[g]
            mass = np.bincount(pu.index(self.ends[acts]), weights=c_tree[acts], minlength=pu.size)
            if node_mass is not None:
                decs = self._group_decisions[g]
                mass += np.bincount(
                    pu.index(self.nodes[decs]), weights=node_mass[decs], minlength=pu.size
                )
            pu.push(mass, visits)
            sel = self._group_edges[g]
            np.add.at(visits, self._action_edges[sel], c_phi[self._edge_owner[sel]])
        grad = np.zeros(self.n_cost_features)
        for graph, visits in visits_of.values():
            grad += graph.feature_counts(visits)
        return grad


@dataclass
class _PathUnion:
    """The union of the shortest paths from some nodes to the goal: a small in-tree.

    Attributes
    ----------
    nodes : array of int, shape (U,)
        Sorted node ids on the paths (the goal included).
    parent : array of int, shape (U,)
        Position in ``nodes`` of every node's successor; ``U`` (a sink) for the goal.
    edge : array of int, shape (U,)
        Edge id to the successor; -1 for the goal.
    """

    nodes: np.ndarray
    parent: np.ndarray
    edge: np.ndarray

    @classmethod
    def build(cls, graph: Graph, goal: int, pred: np.ndarray, query: np.ndarray) -> _PathUnion:
        marked = np.zeros(graph.n_nodes, dtype=bool)
        marked[goal] = True
        frontier = query[query != goal]
        found = [np.array([goal]), frontier]
        marked[frontier] = True
        while frontier.size:  # one step along every path at once (repeats removed at the end)
            step = pred[frontier]
            step = step[~marked[step]]
            marked[step] = True
            found.append(step)
            frontier = step
        nodes = np.unique(np.concatenate(found))
        succ = pred[nodes]
        is_goal = nodes == goal
        parent = np.searchsorted(nodes, np.where(is_goal, goal, succ))
        parent[is_goal] = nodes.size
        edge = np.full(nodes.size, -1, dtype=np.int64)
        edge[~is_goal] = graph.edge_ids(nodes[~is_goal], succ[~is_goal])
        return cls(nodes, parent, edge)

    @property
    def size(self) -> int:
        return int(self.nodes.size)

    def index(self, nodes: np.ndarray) -> np.ndarray:
        """Positions of ``nodes`` (all on the paths) in :attr:`nodes`."""
        return np.searchsorted(self.nodes, nodes)

    def push(self, mass: np.ndarray, visits: np.ndarray) -> None:
        """Add to ``visits`` (E,) the edge counts when every node sends ``mass`` (U,) to the goal.

        Subtree sums by doubling: ``sum_{j < 2^K} P^j = prod_k (I + P^(2^k))`` with ``P`` the push
        to the successor, so K = log2(depth) vectorised passes (no loop over the depth).
        """
        u = self.size
        total = np.append(mass.astype(np.float64), 0.0)  # last slot: the sink beyond the goal
        anc = np.append(self.parent, u)
        while True:
            total += np.bincount(anc, weights=total, minlength=u + 1)
            total[u] = 0.0
            jump = anc[anc]
            if np.all(jump == u):
                break
            anc = jump
        keep = self.edge >= 0
        np.add.at(visits, self.edge[keep], total[:u][keep])


def _split_by(labels: np.ndarray, n: int) -> list[np.ndarray]:
    """Indices of every label ``0..n-1`` in ``labels`` (sorted within each), in O(len log len)."""
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels, minlength=n)
    return np.split(order, np.cumsum(counts)[:-1])


@dataclass
class _Evaluation:
    unions: list[_PathUnion]
    action_cost: np.ndarray  # C(o, a), (n_actions_total,)
    end_value: np.ndarray  # J(T(o, a)), (n_actions_total,)
    node_value: np.ndarray  # J(s_t), (n_decisions,)


def optimal_feature_counts(
    graph: Graph, costs: Any, goal: int, actions: Sequence[Any]
) -> np.ndarray:
    """``F*(o, a)`` of Eq. 2 for every action, from one shortest-path tree.

    Parameters
    ----------
    graph : Graph
    costs : array of float, shape (E,)
        Non-negative edge costs (``graph.edge_costs(w_c)``).
    goal : int
    actions : sequence of edge ids or edge-id paths, length n

    Returns
    -------
    array of float, shape (n, d)
        Cost features along every action and then along the shortest path from its end.

    Notes
    -----
    The edges of every action and of its end's shortest path are gathered as visit counts, an
    (n, E) sparse matrix, and multiplied by the features once. Node features are the cost of
    entering a node, so along a path they are the sum over the entered nodes (the heads of its
    edges): the counts are moved to the heads, (n, N), first. Neither (E, d) nor (N, d) is built,
    so this stays small with millions of edges and sparse features.
    """
    tree = cost_to_go(graph, costs, goal)
    acts = [np.atleast_1d(np.asarray(a)) for a in actions]
    for i, a in enumerate(acts):
        if (
            a.ndim != 1
            or a.size == 0
            or not np.issubdtype(a.dtype, np.integer)
            or a.min() < 0
            or a.max() >= graph.n_edges
        ):
            raise InvalidDemonstrationError(
                f"action {i} must be an edge id or a non-empty 1-D sequence of edge ids in "
                f"0..{graph.n_edges - 1}; got {actions[i]!r}."
            )
    n = len(acts)
    ends = np.array([int(graph.heads[a[-1]]) for a in acts], dtype=np.int64)
    bad = np.flatnonzero(~np.isfinite(tree.values[ends]))
    if bad.size:
        i = int(bad[0])
        raise NoPathError(
            f"the goal {goal} cannot be reached from node {int(ends[i])}, where action {i} ends; "
            "drop that action or connect its end to the goal."
        )
    rows = [np.repeat(np.arange(n), [a.size for a in acts])]
    cols = [np.concatenate(acts).astype(np.int64)] if n else [np.zeros(0, np.int64)]
    # Walk every end's shortest path at once, one step per pass (the tree's depth passes).
    owner, at = np.arange(n), ends
    while True:
        live = at != goal
        owner, at = owner[live], at[live]
        if at.size == 0:
            break
        rows.append(owner)
        cols.append(tree.next_edge[at].astype(np.int64))
        at = tree.next_node[at]
    r, c = np.concatenate(rows), np.concatenate(cols)
    ones = np.ones(r.size)
    if graph.feature_kind == "edge":
        visits = sp.csr_matrix((ones, (r, c)), shape=(n, graph.n_edges))
        out = visits @ graph.edge_features
    else:
        entered = sp.csr_matrix((ones, (r, graph.heads[c])), shape=(n, graph.n_nodes))
        out = entered @ graph.node_features
    out = out.toarray() if sp.issparse(out) else np.asarray(out)
    return out.astype(np.float64, copy=False).reshape(n, graph.n_features)


# ------------------------------------------------------------------------------------- the kernels
def _segment_logsumexp_neg(
    energies: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per decision ``-softmin = log sum_a exp(-E_a)`` and the Gibbs probabilities (flat)."""
    starts = offsets[:-1]
    m = np.minimum.reduceat(energies, starts)
    sizes = np.diff(offsets)
    z = np.exp(-(energies - np.repeat(m, sizes)))
    s = np.add.reduceat(z, starts)
    lse = -m + np.log(s)
    return lse, z / np.repeat(s, sizes)


def _energies(data: DecisionSet, ev: _Evaluation, wv: np.ndarray) -> np.ndarray:
    """``E~(o, a) = w_v . f_v(o, a) + C(o, a) + J(T(o, a))`` (Eq. 2), flat (n_actions_total,)."""
    value = data.value_matrix @ wv if wv.size else 0.0
    return value + ev.action_cost + ev.end_value


def gibbs_policy(data: DecisionSet, w: Any, *, log: bool = False) -> list[np.ndarray]:
    """The Gibbs / IOHC policy ``p(a | o)`` of Eq. 1 and 2 at every decision.

    Parameters
    ----------
    data : DecisionSet
    w : array, shape (k + d,)
        ``(w_v; w_c)``.
    log : bool, default False
        Return ``log p(a | o) = -E~(o, a) - log sum_a' exp(-E~(o, a'))``, computed in log space
        from the energies (a segment log-sum-exp), so it stays finite where ``p`` underflows to 0.

    Returns
    -------
    list of arrays, one per decision, each of shape (n_actions,): probabilities summing to one, or
    their logarithms with ``log=True``.
    """
    wv, wc = data.split_weights(w)
    ev = data._evaluate(wc)
    energies = _energies(data, ev, wv)
    lse, p = _segment_logsumexp_neg(energies, data.offsets)
    if log:
        return data.split(-energies - np.repeat(lse, np.diff(data.offsets)))
    return data.split(p)


def gibbs_nll(data: DecisionSet, w: Any, l2: float = 0.0) -> tuple[float, np.ndarray]:
    """Negative log-likelihood of Eq. 3 and its (sub)gradient.

    ``l(w) = sum_t E~(o_t, a_t) + log sum_a exp(-E~(o_t, a)) + l2 / 2 ||w||^2`` with gradient
    ``sum_t G(o_t, a_t) - E_p[G(o_t, a)] + l2 w``, ``G = (f_v; F*)`` (Sec. 2.3). Where shortest
    paths tie, the tree's path gives a valid subgradient.

    Parameters
    ----------
    data : DecisionSet
    w : array, shape (k + d,)
    l2 : float
        Regularisation ``lambda >= 0``.

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    wv, wc = data.split_weights(w)
    w = np.concatenate([wv, wc])
    ev = data._evaluate(wc)
    energies = _energies(data, ev, wv)
    lse, p = _segment_logsumexp_neg(energies, data.offsets)
    loss = float(np.sum(energies[data.chosen] + lse)) + 0.5 * l2 * float(w @ w)
    beta = -p
    beta[data.chosen] += 1.0  # 1[a = a_t] - p(a | o_t)
    grad_v = data.value_matrix.T @ beta
    grad_c = data._cost_gradient(ev, beta, beta)
    return loss, np.concatenate([grad_v, grad_c]) + l2 * w


def perceptron_loss(data: DecisionSet, w: Any) -> tuple[float, np.ndarray]:
    """Perceptron objective ``h(w) = sum_i C(xi_i) - min_xi C(xi)`` (Eq. 6), a convex lower bound.

    ``C(xi_i)`` is the cost of the demonstrated trajectory (its actions' paths) and the minimum is
    ``J(s_1)``, the cost-to-go of its first node. Value weights do not enter (their gradient is 0).
    Degenerate as an objective: ``w_c = 0`` minimises it (the paper's footnote 2).

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    data.require_chains("the perceptron objective (Eq. 6)")
    wv, wc = data.split_weights(w)
    ev = data._evaluate(wc)
    first = data.is_first
    loss = float(np.sum(ev.action_cost[data.chosen]) - np.sum(ev.node_value[first]))
    c_phi = np.zeros(data.n_actions_total)
    c_phi[data.chosen] = 1.0
    node_mass = np.where(first, -1.0, 0.0)
    grad_c = data._cost_gradient(ev, c_phi, np.zeros(data.n_actions_total), node_mass)
    return loss, np.concatenate([np.zeros(wv.size), grad_c])


def expert_augmentation_loss(data: DecisionSet, w: Any) -> tuple[float, np.ndarray]:
    """Expert-augmentation objective (Sec. 4.2), a convex upper bound of the NLL.

    The energy of the expert's action at step ``t`` becomes the cost of the rest of the expert's own
    trajectory, ``w_v . f_v(o_t, a_t) + sum_{tau >= t} C(o_tau, a_tau)`` (linear in ``w``),
    instead of ``w_v . f_v + C(o_t, a_t) + J(s_{t+1})``; the other actions keep their Eq. 2
    energies. Since ``J(s_{t+1})`` is at most the cost of the expert's remaining path, the
    expert's action loses probability and the NLL of this policy bounds ``l``
    from above. It is convex: linear minus a soft-min of concave functions.

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    data.require_chains("the expert-augmentation objective (Sec. 4.2)")
    wv, wc = data.split_weights(w)
    ev = data._evaluate(wc)
    energies = _energies(data, ev, wv)
    chosen_cost = ev.action_cost[data.chosen]
    # Suffix sums along every trajectory: sum_{tau >= t} C(o_tau, a_tau).
    suffix = _suffix_sum(chosen_cost, data)
    value = data.value_matrix[data.chosen] @ wv if wv.size else 0.0
    energies[data.chosen] = value + suffix
    lse, p = _segment_logsumexp_neg(energies, data.offsets)
    loss = float(np.sum(energies[data.chosen] + lse))
    beta = -p
    beta[data.chosen] += 1.0
    c_val = beta
    c_tree = beta.copy()
    c_tree[data.chosen] = 0.0
    # The chosen energy at t holds C(a_tau) for all tau >= t: a_tau's phi gets sum_{t <= tau}
    # beta_t.
    c_phi = beta.copy()
    c_phi[data.chosen] = _prefix_sum(beta[data.chosen], data)
    grad_v = data.value_matrix.T @ c_val
    grad_c = data._cost_gradient(ev, c_phi, c_tree)
    return loss, np.concatenate([grad_v, grad_c])


def soft_backup_loss(data: DecisionSet, w: Any) -> tuple[float, np.ndarray]:
    """Soft-backup objective ``l~(w)`` of Algorithm 2 and Theorem 4.1 (convex), with value features.

    Backward along every trajectory (Algorithm 2), with ``J~ = 0`` at the goal,

        J~(o_t) = -log( sum_{a != a_t} exp(-E~(o_t, a))
                        + exp(-w_v . f_v(o_t, a_t) - C(o_t, a_t) - J~(o_{t+1})) ),            (7)

    and ``l~(w) = sum_t [w_v . f_v(o_t, a_t) + C(o_t, a_t)] - J~(o_1)`` (Theorem 4.1). With complete
    action sets and ``w_v = 0``: ``h(w) <= l~(w) <= l(w) <= h(w) + |xi| log |A|`` (the paper's Eq. 9
    puts ``l~`` above ``l``; see the module docstring).

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    data.require_chains("the soft-backup objective (Algorithm 2)")
    wv, wc = data.split_weights(w)
    ev = data._evaluate(wc)
    energies = _energies(data, ev, wv)
    n_dec = data.n_decisions
    sizes = np.diff(data.offsets)
    # log alpha_t = log sum_{a != a_t} exp(-E~) (line 5), by masking the chosen action out.
    masked = energies.copy()
    masked[data.chosen] = np.inf
    m = np.minimum.reduceat(masked, data.offsets[:-1])
    safe_m = np.where(np.isfinite(m), m, 0.0)
    z = np.exp(-(masked - np.repeat(safe_m, sizes)))
    s = np.add.reduceat(z, data.offsets[:-1])
    with np.errstate(divide="ignore"):
        log_alpha = np.where(s > 0, -safe_m + np.log(s), -np.inf)
    value = data.value_matrix[data.chosen] @ wv if wv.size else np.zeros(n_dec)
    c_chosen = value + ev.action_cost[data.chosen]  # E + C of the expert's action (line 6)
    j_soft = np.zeros(n_dec)
    log_p_chosen = np.zeros(n_dec)
    nxt = np.arange(n_dec) + 1
    for lvl in range(int(data.steps_to_end.max()) + 1):
        idx = np.flatnonzero(data.steps_to_end == lvl)
        j_next = np.zeros(idx.size) if lvl == 0 else j_soft[nxt[idx]]
        a2 = -(c_chosen[idx] + j_next)
        j_soft[idx] = -np.logaddexp(log_alpha[idx], a2)  # line 7
        log_p_chosen[idx] = a2 + j_soft[idx]
    first = data.is_first
    loss = float(np.sum(c_chosen) - np.sum(j_soft[first]))
    # Gradient: grad J~(o_1) = sum_t pi_t [sum_{a != a_t} p~_ta G_a + p~_t,chosen g_t] with
    # pi_t = prod_{tau < t} p~_tau,chosen (exclusive cumulative product along the trajectory).
    log_pi = _prefix_sum(log_p_chosen, data) - log_p_chosen
    pi = np.exp(log_pi)
    p_tilde = np.exp(-energies + np.repeat(j_soft, sizes))  # for a != a_t
    coef = -np.repeat(pi, sizes) * p_tilde
    coef[data.chosen] = 1.0 - np.exp(log_pi + log_p_chosen)  # 1 - pi_{t+1}, on (f_v; phi) only
    c_tree = coef.copy()
    c_tree[data.chosen] = 0.0
    grad_v = data.value_matrix.T @ coef
    grad_c = data._cost_gradient(ev, coef, c_tree)
    return loss, np.concatenate([grad_v, grad_c])


def _prefix_sum(x: np.ndarray, data: DecisionSet) -> np.ndarray:
    """Inclusive cumulative sum of per-decision ``x`` within every trajectory."""
    cs = np.cumsum(x)
    start = data.first_of
    before = np.where(start > 0, cs[np.maximum(start - 1, 0)], 0.0)
    return cs - before


def _suffix_sum(x: np.ndarray, data: DecisionSet) -> np.ndarray:
    """Inclusive reverse cumulative sum of per-decision ``x`` within every trajectory."""
    pre = _prefix_sum(x, data)
    last_idx = np.arange(x.size) + data.steps_to_end
    return pre[last_idx] - pre + x


def _count_iterations(history: list[dict[str, Any]]) -> int:
    """Accepted iterations in a (multi-stage) history: every record but each stage's first."""
    return sum(1 for h in history if int(h["iteration"]) > 0)


_SURROGATES = {
    "perceptron": perceptron_loss,
    "expert_augmentation": expert_augmentation_loss,
    "soft_backup": soft_backup_loss,
}


# ------------------------------------------------------------------------------------- estimator
class GibbsIOC:
    """Gibbs IOC / inverse optimal heuristic control estimator (paper 000, Eq. 2 and 3, Sec. 3).

    Without value features this is the (generalised) Gibbs IOC model of Eq. 1; with value features
    it is IOHC (Eq. 2). ``fit`` follows the three-stage strategy of Sec. 3:

    1. ``w_v = 0``; optimise ``w_c`` on the almost-convex Gibbs NLL (optionally started from the
       minimiser of a convex surrogate of Sec. 4, ``surrogate_init``);
    2. ``w_c`` fixed; optimise the convex problem in ``w_v`` (with ``q_feature=True`` the fixed
       Q-values ``C + J`` of stage 1 enter as one more value feature with a positive weight, started
       at 1, so stage 2 can only improve on stage 1);
    3. ``w_v`` and ``w_c`` jointly.

    Stages 2 and 3 run only when there are value features.

    The hyperparameters follow :class:`hioc.MaxEntIOC` (same names, same validation messages);
    the defaults that differ are ``optimizer="eg"`` (paper 000's Algorithm 1), ``max_iter=200`` and
    ``tol=1e-7`` (first-order steps, see ``docs/gibbs.md``). MaxEntIOC's ``init`` (an array of start
    weights) is ``cost_init`` here (one start value for every cost weight).

    Parameters
    ----------
    value_features : ValueFeatures, optional
        ``f_v(o, a)``; ``None`` gives plain Gibbs IOC.
    l2 : float, default 0.0
        Regularisation ``lambda`` of Eq. 3.
    optimizer : {"eg", "lbfgs"}, default "eg"
        Exponentiated gradient (Algorithm 1) or L-BFGS-B. EG keeps cost weights strictly positive by
        multiplicative steps; value weights, which may be negative, take additive steps (the
        ``positive`` mask of :func:`hioc.optim.exponentiated_gradient`). L-BFGS bounds the cost
        weights below by 0 and leaves value weights free.
    step : float, default 0.1
        Initial EG step size (adapted by backtracking).
    max_iter : int, default 200
        Iterations per stage, at least 1.
    tol : float, default 1e-7
        Relative loss decrease to stop a stage, in (0, inf).
    surrogate_init : {None, "perceptron", "expert_augmentation", "soft_backup"}, default None
        Convex surrogate (Sec. 4) optimised first, from ``cost_init``, to start stage 1.
    q_feature : bool, default False
        Use stage 1's fixed Q-values as a value feature in stage 2 (Sec. 3).
    cost_init : float, default 1.0
        Starting value of every cost weight (Algorithm 1 starts log-weights at 0, i.e. 1).
    progress : bool, default True
        Progress bars on a terminal (silent in CI and in pipes).

    Attributes
    ----------
    weights_ : array, shape (k + d,)
        ``(w_v; w_c)``.
    value_weights_ : array, shape (k,)
    cost_weights_ : array, shape (d,)
    history_ : list of dict
        Every optimiser record of every stage, in order (keys of :mod:`hioc.optim` plus
        ``stage``). Each stage starts with its ``iteration`` 0 record (the loss at the stage's
        start), so ``history_[0]["iteration"] == 0``.
    stage_results_ : dict of str to OptimizeResult
        Keys ``"init:<surrogate>"`` (with ``surrogate_init``), ``"stage1"``, ``"stage2"``,
        ``"stage3"``.
    loss_ : float
        Final NLL (Eq. 3) on the training data.
    converged_ : bool
        Whether every stage met its stopping tolerance (rather than ``max_iter``).
    n_iter_ : int
        Accepted iterations over all stages (the records with ``iteration > 0``).
    n_features_in_ : int
        ``k + d``, the length of ``weights_``.
    n_value_features_, n_cost_features_ : int
    """

    _KIND = "hioc.GibbsIOC"
    _OLD_KINDS = ("GibbsIOC",)  # files written before the kind was namespaced

    def __init__(
        self,
        *,
        value_features: ValueFeatures | None = None,
        l2: float = 0.0,
        optimizer: str = "eg",
        step: float = 0.1,
        max_iter: int = 200,
        tol: float = 1e-7,
        surrogate_init: str | None = None,
        q_feature: bool = False,
        cost_init: float = 1.0,
        progress: bool = True,
    ) -> None:
        self.value_features = value_features
        self.l2 = l2
        self.optimizer = optimizer
        self.step = step
        self.max_iter = max_iter
        self.tol = tol
        self.surrogate_init = surrogate_init
        self.q_feature = q_feature
        self.cost_init = cost_init
        self.progress = progress

    # -- parameters
    def get_params(self) -> dict[str, Any]:
        """Hyperparameters as given to ``__init__``."""
        names = (
            "value_features l2 optimizer step max_iter tol surrogate_init q_feature cost_init "
            "progress"
        ).split()
        return {n: getattr(self, n) for n in names}

    def _validate_params(self) -> None:
        name = type(self).__name__
        # The same checks (and messages) as MaxEntIOC's for the shared hyperparameters.
        check_param(name, "l2", self.l2, float, 0.0, None, closed="left")
        check_choice(name, "optimizer", self.optimizer, ("eg", "lbfgs"))
        check_param(name, "max_iter", self.max_iter, int, 1, None, closed="left")
        check_param(name, "tol", self.tol, float, 0.0, None)
        check_param(name, "step", self.step, float, 0.0, None)
        check_choice(name, "surrogate_init", self.surrogate_init, (None, *_SURROGATES))
        check_param(name, "q_feature", self.q_feature, bool)
        check_param(name, "cost_init", self.cost_init, float, 0.0, None)
        check_param(name, "progress", self.progress, bool)
        if self.value_features is not None and not isinstance(self.value_features, ValueFeatures):
            raise InvalidParameterError(
                f"The 'value_features' parameter of {name} must be a ValueFeatures or None. Got "
                f"{self.value_features!r} instead."
            )

    # -- fitting
    def fit(self, trajectories: Any) -> GibbsIOC:
        """Fit the weights to demonstrations by the three-stage strategy of Sec. 3.

        Parameters
        ----------
        trajectories : sequence
            Demonstrations (:class:`hioc.Demonstration`), sequences of :class:`Decision` (one trip
            each), or single decisions; or an already built :class:`DecisionSet`.

        Returns
        -------
        self
        """
        self._validate_params()
        data = self._data(trajectories)
        for graph, _ in data._groups:
            feats = graph.edge_features if graph.feature_kind == "edge" else graph.node_features
            lo = feats.min() if not sp.issparse(feats) else min(feats.data.min(initial=0.0), 0.0)
            if lo < 0:
                raise InvalidParameterError(
                    f"cost features must be non-negative so that positive cost weights give "
                    f"non-negative edge costs (Dijkstra); a graph has a feature value {lo:.4g}. "
                    "Shift or rescale the features, e.g. f - f.min(axis=0)."
                )
        k, d = data.n_value_features, data.n_cost_features
        history: list[dict[str, Any]] = []
        results: dict[str, OptimizeResult] = {}
        l2 = float(self.l2)

        def run(name: str, fun: Any, w0: np.ndarray, positive: np.ndarray) -> np.ndarray:
            res = self._optimize(fun, w0, positive, name)
            results[name] = res
            history.extend({**h, "stage": name} for h in res.history)
            return res.x

        wc = np.full(d, float(self.cost_init))
        if self.surrogate_init is not None:
            surrogate = _SURROGATES[self.surrogate_init]

            def fun_init(wc_: np.ndarray) -> tuple[float, np.ndarray]:
                loss, grad = surrogate(data, np.concatenate([np.zeros(k), wc_]))
                return loss + 0.5 * l2 * float(wc_ @ wc_), grad[k:] + l2 * wc_

            wc = run(f"init:{self.surrogate_init}", fun_init, wc, np.ones(d, bool))
            wc = np.maximum(wc, 1e-12) if self.optimizer == "eg" else wc

        # Stage 1: w_v = 0, the almost-convex Gibbs model (Thm 3.2).
        def fun1(wc_: np.ndarray) -> tuple[float, np.ndarray]:
            loss, grad = gibbs_nll(data, np.concatenate([np.zeros(k), wc_]), l2)
            return loss, grad[k:]

        wc = run("stage1", fun1, wc, np.ones(d, bool))
        wv = np.zeros(k)
        if k > 0:
            # Stage 2: w_c fixed -> multinomial logistic regression in w_v (convex).
            ev = data._evaluate(wc)
            q = ev.action_cost + ev.end_value
            if self.q_feature:
                fv = np.column_stack([data.value_matrix, q])
                base = np.zeros(data.n_actions_total)
                w2 = np.concatenate([np.zeros(k), [1.0]])
                pos2 = np.concatenate([np.zeros(k, bool), [True]])
            else:
                fv, base = data.value_matrix, q
                w2, pos2 = np.zeros(k), np.zeros(k, bool)
            fixed_l2 = 0.5 * l2 * float(wc @ wc)

            def fun2(w_: np.ndarray) -> tuple[float, np.ndarray]:
                energies = fv @ w_ + base
                lse, p = _segment_logsumexp_neg(energies, data.offsets)
                beta = -p
                beta[data.chosen] += 1.0
                reg = 0.5 * l2 * float(w_[:k] @ w_[:k]) + fixed_l2
                g = fv.T @ beta
                g[:k] += l2 * w_[:k]
                return float(np.sum(energies[data.chosen] + lse)) + reg, g

            w2 = run("stage2", fun2, w2, pos2)
            wv = w2[:k]
            if self.q_feature:
                # w_q * (C + J under w_c) equals C + J under w_q * w_c: same shortest paths.
                wc = wc * max(float(w2[k]), 1e-12)

            # Stage 3: joint.
            def fun3(w_: np.ndarray) -> tuple[float, np.ndarray]:
                return gibbs_nll(data, w_, l2)

            pos3 = np.concatenate([np.zeros(k, bool), np.ones(d, bool)])
            w3 = run("stage3", fun3, np.concatenate([wv, wc]), pos3)
            wv, wc = w3[:k], w3[k:]
        self.weights_ = np.concatenate([wv, wc])
        self.value_weights_ = wv
        self.cost_weights_ = wc
        self.n_value_features_ = k
        self.n_cost_features_ = d
        self.history_ = history
        self.stage_results_ = results
        self.loss_ = gibbs_nll(data, self.weights_, l2)[0]
        self.converged_ = all(bool(r.converged) for r in results.values())
        self.n_iter_ = _count_iterations(history)
        self.n_features_in_ = k + d
        return self

    def _optimize(
        self, fun: Any, w0: np.ndarray, positive: np.ndarray, name: str
    ) -> OptimizeResult:
        if self.optimizer == "eg":
            return exponentiated_gradient(
                fun,
                w0,
                step=float(self.step),
                max_iter=int(self.max_iter),
                tol=float(self.tol),
                positive=positive,
                progress=self.progress,
                desc=f"GibbsIOC {name}",
            )
        bounds = [(0.0, None) if p else (None, None) for p in positive]
        return lbfgs(
            fun,
            w0,
            bounds=bounds,
            max_iter=int(self.max_iter),
            tol=float(self.tol),
            progress=self.progress,
            desc=f"GibbsIOC {name}",
        )

    def _data(self, trajectories: Any) -> DecisionSet:
        if isinstance(trajectories, DecisionSet):
            if trajectories.value_features is not self.value_features:
                raise InvalidParameterError(
                    "the DecisionSet was built with other value features than this estimator's; "
                    "build it with DecisionSet(trajectories, estimator.value_features)."
                )
            return trajectories
        return DecisionSet(trajectories, self.value_features)

    # -- prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "weights_"):
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted yet; call fit(...) or load(path) first."
            )

    def predict_proba(self, trajectories: Any) -> list[np.ndarray]:
        """``p(a | o)`` (Eq. 2) at every decision: a list of (n_actions,) arrays summing to one."""
        self._check_fitted()
        return gibbs_policy(self._data(trajectories), self.weights_)

    def predict(self, trajectories: Any) -> np.ndarray:
        """Index of the most likely action at every decision, shape (n_decisions,)."""
        return np.array(
            [int(np.argmax(p)) for p in self.predict_proba(trajectories)], dtype=np.int64
        )

    def log_likelihood(self, trajectories: Any) -> np.ndarray:
        """``log p(a_t | o_t)`` of every demonstrated decision, shape (n_decisions,).

        Computed in log space (``gibbs_policy(..., log=True)``): finite wherever the energies are,
        even where ``p`` itself underflows to 0.
        """
        self._check_fitted()
        data = self._data(trajectories)
        log_p = np.concatenate(gibbs_policy(data, self.weights_, log=True))
        return log_p[data.chosen]

    def score(self, trajectories: Any) -> float:
        """Average log-probability of the demonstrated decisions (the paper's Table 2 metric)."""
        return float(np.mean(self.log_likelihood(trajectories)))

    # -- persistence
    def save(self, path: str | Path) -> Path:
        """Write the fitted model to a versioned ``.npz`` with a JSON header (``hioc._io``).

        Value features are stored by their ``get_config()`` (the built-in ones have one); others
        must be passed again to :meth:`load`.
        """
        self._check_fitted()
        params = {k: v for k, v in self.get_params().items() if k != "value_features"}
        vf = self.value_features
        extra = {
            "value_features": None if vf is None else vf.get_config(),
            "has_value_features": vf is not None,
            "n_value_features": self.n_value_features_,
            "n_cost_features": self.n_cost_features_,
            "loss": self.loss_,
            "converged": self.converged_,
            "n_iter": self.n_iter_,
            "history": self.history_,
        }
        return save_model(path, self._KIND, params, {"weights": self.weights_}, extra)

    @classmethod
    def load(cls, path: str | Path, *, value_features: ValueFeatures | None = None) -> GibbsIOC:
        """Read a model written by :meth:`save` (also files of the older kind ``"GibbsIOC"``).

        Parameters
        ----------
        value_features : ValueFeatures, optional
            Needed when the saved model's value features had no config (user-defined ones).
        """
        try:
            header, arrays = load_model(path, cls._KIND)
        except HiocError as err:
            for kind in cls._OLD_KINDS:
                try:
                    header, arrays = load_model(path, kind)
                    break
                except HiocError:
                    continue
            else:
                raise err from None
        meta = header["extra"]
        params = dict(header["params"])
        if "init" in params:  # older files: the surrogate was called `init`
            params["surrogate_init"] = params.pop("init")
        weights = np.asarray(arrays["weights"], dtype=np.float64)
        if value_features is None and meta["has_value_features"]:
            if meta["value_features"] is None:
                raise InvalidParameterError(
                    f"the model in {str(path)!r} used user-defined value features that cannot be "
                    "saved; pass them again: GibbsIOC.load(path, value_features=...)."
                )
            value_features = value_features_from_config(meta["value_features"])
        model = cls(value_features=value_features, **params)
        k = int(meta["n_value_features"])
        model.weights_ = weights
        model.value_weights_ = weights[:k]
        model.cost_weights_ = weights[k:]
        model.n_value_features_ = k
        model.n_cost_features_ = int(meta["n_cost_features"])
        model.history_ = meta["history"]
        model.stage_results_ = {}
        model.loss_ = float(meta["loss"])
        model.converged_ = bool(meta.get("converged", False))
        model.n_iter_ = int(meta.get("n_iter", _count_iterations(model.history_)))
        model.n_features_in_ = int(weights.size)
        return model

    def __repr__(self) -> str:
        args = ", ".join(
            f"{k}={v!r}" for k, v in self.get_params().items() if v is not None and k != "progress"
        )
        return f"{type(self).__name__}({args})"
