"""Decision data compiled for the Gibbs / IOHC model of paper 000: energies and their gradients.

A :class:`DecisionSet` holds decisions (:class:`hioc.data.DecisionArrays`) together with the
value features of every candidate action, and evaluates, for cost weights ``w_c``, the three
quantities every loss of the model needs (Eq. 1-3 and Sec. 4):

* ``C(o, a)``, the cost of every action's edges;
* ``J(T(o, a))``, the **hard** cost-to-go of every action's end (Dijkstra to the goal);
* ``J(s_t)``, the cost-to-go of every decision's node.

and the cost part of a gradient, ``sum_a c_a F(phi_a) + t_a F_path(T_a) + sum_i m_i F_path(s_i)``
(:meth:`DecisionSet.cost_gradient`). Nothing materialises ``F*`` per action: the coefficients are
pushed from the action ends down the shortest-path tree to the goal, which gives edge visit
counts, then one ``graph.feature_counts`` per graph. One Dijkstra per distinct (graph, goal) and
evaluation, whatever the number of decisions and actions; this stays cheap with per-edge
"unique cost" features (d in the hundreds of thousands).

:func:`optimal_feature_counts` gives ``F*(o, a)`` itself, for checking and for small problems.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from hioc._validation import as_float_array
from hioc.data import Decision, Demonstration
from hioc.decisions import DecisionArrays, reaches
from hioc.errors import InvalidDemonstrationError, InvalidParameterError, NoPathError
from hioc.graph import Graph
from hioc.planning import PathUnion, check_costs, cost_to_go, partial_cost_to_go, path_union
from hioc.value_features import ValueFeatures

__all__ = [
    "DecisionSet",
    "Evaluation",
    "decisions_from_path",
    "optimal_feature_counts",
    "segment_log_partition",
]


def segment_log_partition(
    energies: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per decision ``log sum_a exp(-E_a)`` (shape (M,)) and the Gibbs probabilities (flat, (A,)).

    Shifted by every decision's smallest energy, so no ``exp`` of a raw energy is taken.
    """
    starts = offsets[:-1]
    m = np.minimum.reduceat(energies, starts)
    sizes = np.diff(offsets)
    z = np.exp(-(energies - np.repeat(m, sizes)))
    s = np.add.reduceat(z, starts)
    return -m + np.log(s), z / np.repeat(s, sizes)


def decisions_from_path(
    graph: Graph, nodes: Any, goal: int | None = None, *, info: dict[str, Any] | None = None
) -> list[Decision]:
    """Turn a demonstrated node path into decisions whose actions are the out-edges (Eq. 1).

    Out-edges whose head cannot reach the goal (a one-way dead end) are left out of the action
    set: there ``J = inf``, so the Gibbs policy gives them probability 0 anyway. ``chosen`` indexes
    the remaining actions. :meth:`DecisionArrays.from_paths` builds the same decisions for many
    paths at once, as flat arrays.

    Parameters
    ----------
    graph : Graph
    nodes : array of int, shape (T + 1,)
        The path; consecutive nodes must be joined by edges. It may revisit nodes.
    goal : int, optional
        Goal of the trip (default: the last node). A path that does not end at its goal gives
        decisions that :func:`hioc.gibbs_nll` accepts but the trajectory surrogates refuse.
    info : dict, optional
        Passed to every decision.

    Returns
    -------
    list of Decision, length T (one per step; ``history`` is the path up to each step).

    Raises
    ------
    NoPathError
        When the goal cannot be reached from the end of a demonstrated step (that step, and so
        the demonstration, would have probability zero).
    """
    arrays = DecisionArrays.from_paths(graph, [nodes], None if goal is None else [goal])
    decs = arrays.decisions
    if info is None:
        return decs
    return [Decision(d.graph, d.goal, d.node, d.actions, d.chosen, d.history, info) for d in decs]


@dataclass
class Evaluation:
    """What one set of cost weights gives every action and decision of a :class:`DecisionSet`.

    Attributes
    ----------
    action_cost : array, shape (A,)
        ``C(o, a)``.
    end_value : array, shape (A,)
        ``J(T(o, a))``.
    node_value : array, shape (M,)
        ``J(s_t)``.
    trees : list of hioc.planning.PathUnion
        One per (graph, goal) group, for :meth:`DecisionSet.cost_gradient` (empty when
        evaluated with ``trees=False``).
    """

    action_cost: np.ndarray
    end_value: np.ndarray
    node_value: np.ndarray
    trees: list[PathUnion]


class DecisionSet:
    """Decisions and their value features, compiled for fast evaluation of Eq. 1-3 and Sec. 4.

    Build it once; every loss takes it with a weight vector ``w = (w_v; w_c)``.

    Parameters
    ----------
    trajectories : DecisionArrays or sequence
        A :class:`hioc.data.DecisionArrays`, or items each of which is a
        :class:`hioc.Demonstration` (its decisions are the out-edges at every step), a sequence of
        :class:`hioc.Decision` in the order taken (one trip), or a single :class:`hioc.Decision`.
    value_features : ValueFeatures, optional
        Value features ``f_v(o, a)`` (Eq. 2), evaluated once here; ``None`` for plain Gibbs IOC.

    Attributes
    ----------
    arrays : DecisionArrays
        The decisions (their public arrays: nodes, goals, actions, histories, trajectory labels).
    n_value_features : int
        ``k``, the length of ``w_v``.
    n_cost_features : int
        ``d``, the length of ``w_c`` (the graphs' feature count).
    offsets : array of int, shape (M + 1,)
        The actions of decision ``i`` are ``offsets[i]:offsets[i + 1]`` in the flat action arrays.
    chosen : array of int, shape (M,)
        Flat index of every demonstrated action (``arrays.chosen`` is the index within the decision).
    ends, action_decision : array of int, shape (A,)
    nodes : array of int, shape (M,)
    value_matrix : array of float, shape (A, k)
        ``f_v(o, a)`` of every action.
    trajectory : array of int, shape (M,)
        Trajectory label of every decision; ``trajectory_index`` numbers them 0..n_trajectories-1.
    is_first, is_last : array of bool, shape (M,)
        First / last decision of its trajectory.
    chain_ok : array of bool, shape (n_trajectories,)
        Whether each trajectory is a chain of decisions ending at its goal (Sec. 4 needs it).

    Notes
    -----
    Every evaluation runs one Dijkstra per distinct (graph, goal), bounded by a distance limit
    learnt from the previous evaluation on this set (1.5 times the largest cost-to-go it needed);
    when a needed node lies beyond the limit, the limit widens and the search reruns, so results
    never depend on the cache. Reuse one ``DecisionSet`` across calls (``GibbsIOC.fit`` accepts one)
    to benefit from it.
    """

    def __init__(self, trajectories: Any, value_features: ValueFeatures | None = None) -> None:
        arrays = _as_arrays(trajectories)
        self.arrays = arrays
        self.value_features = value_features
        self.n_cost_features = int(arrays.graphs[0].n_features)
        n_dec = arrays.n_decisions
        sizes = arrays.n_actions
        self.offsets = arrays.offsets
        self.n_actions_total = arrays.n_actions_total
        self.action_decision = arrays.action_decision
        self.chosen = arrays.chosen_action
        self.ends = arrays.ends
        self.nodes = arrays.node
        self.trajectory = arrays.trajectory
        self.log_n_actions = np.log(sizes.astype(np.float64))
        first = np.ones(n_dec, dtype=bool)
        first[1:] = self.trajectory[1:] != self.trajectory[:-1]
        last = np.ones(n_dec, dtype=bool)
        last[:-1] = first[1:]
        self.is_first, self.is_last = first, last
        self.trajectory_index = np.cumsum(first) - 1
        self.n_trajectories = int(first.sum())

        # Groups: one Dijkstra per distinct (graph, goal) and evaluation.
        key = arrays.graph_index * (max(g.n_nodes for g in arrays.graphs) + 1) + arrays.goal
        _, rep, group_of = np.unique(key, return_index=True, return_inverse=True)
        self.groups: list[tuple[Graph, int]] = [
            (arrays.graph_of(int(i)), int(arrays.goal[i])) for i in rep
        ]
        self.group = group_of.astype(np.int64)
        n_groups = len(self.groups)
        self._group_actions = _split_by(self.group[self.action_decision], n_groups)
        self._group_decisions = _split_by(self.group, n_groups)
        self._action_edges = arrays.edges
        self._edge_owner = np.repeat(np.arange(self.n_actions_total), arrays.action_lengths)
        owner_group = self.group[self.action_decision[self._edge_owner]]
        self._group_edges = _split_by(owner_group, n_groups)
        # Nodes whose cost-to-go is needed: action ends and decision nodes, per (graph, goal).
        self._group_query = [
            np.unique(np.concatenate([self.ends[a], self.nodes[d]]))
            for a, d in zip(self._group_actions, self._group_decisions, strict=True)
        ]
        self._limits = [np.inf] * n_groups  # Dijkstra distance limits, learnt per call
        self._last: tuple[bytes, Evaluation] | None = None  # w_c and C, J of the last evaluation
        self._check_reachable()
        self._value_matrix(value_features)
        self._chains()

    # -- construction helpers
    def _check_reachable(self) -> None:
        for g, (graph, goal) in enumerate(self.groups):
            acts = self._group_actions[g]
            bad = acts[~reaches(graph, goal, self.ends[acts])]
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
        f = np.asarray(vf.transform(self.arrays), dtype=np.float64)
        if f.shape != (self.n_actions_total, k):
            raise InvalidParameterError(
                f"{vf!r}.transform returned shape {f.shape}; expected (n_actions_total, "
                f"n_features) = ({self.n_actions_total}, {k})."
            )
        if not np.all(np.isfinite(f)):
            a = int(np.flatnonzero(~np.all(np.isfinite(f), axis=1))[0])
            i = int(self.action_decision[a])
            raise InvalidParameterError(
                f"value features of decision {i} (trajectory {int(self.trajectory[i])}, node "
                f"{int(self.nodes[i])}) hold non-finite values {f[a][~np.isfinite(f[a])].tolist()}; "
                "value features must be finite."
            )
        self.n_value_features = k
        self.value_matrix = f

    def _chains(self) -> None:
        """Mark trajectories that are chains ending at the goal (the Sec. 4 surrogates need it)."""
        n_dec = self.n_decisions
        arr = self.arrays
        chosen_end = self.ends[self.chosen]
        ok = np.ones(n_dec, dtype=bool)
        # Last decision of a trajectory: its action ends at the goal.
        ok[self.is_last] = chosen_end[self.is_last] == arr.goal[self.is_last]
        # Any other decision: the next one starts where this one ends, same graph and goal.
        inner = np.flatnonzero(~self.is_last)
        ok[inner] = (
            (arr.node[inner + 1] == chosen_end[inner])
            & (arr.graph_index[inner + 1] == arr.graph_index[inner])
            & (arr.goal[inner + 1] == arr.goal[inner])
        )
        self.chain_ok = np.ones(self.n_trajectories, dtype=bool)
        self.chain_ok[self.trajectory_index[~ok]] = False
        self._chain_break = ok
        idx = np.arange(n_dec)
        last_idx = np.flatnonzero(self.is_last)
        self.steps_to_end = last_idx[np.searchsorted(last_idx, idx)] - idx
        first_idx = np.flatnonzero(self.is_first)
        self.first_of = first_idx[np.searchsorted(first_idx, idx, side="right") - 1]

    def require_chains(self, what: str) -> None:
        """Raise InvalidDemonstrationError unless every trajectory is a chain ending at its goal."""
        if np.all(self.chain_ok):
            return
        i = int(np.flatnonzero(~self._chain_break)[0])
        t = int(self.trajectory[i])
        end = int(self.ends[self.chosen[i]])
        if self.is_last[i]:
            reason = (
                f"its last decision's action ends at node {end}, not at the goal "
                f"{int(self.arrays.goal[i])}"
            )
        else:
            reason = (
                f"decision {i} ends at node {end} but the next decision starts at node "
                f"{int(self.nodes[i + 1])} (or changes graph or goal)"
            )
        raise InvalidDemonstrationError(
            f"{what} needs every trajectory to be a chain of decisions that ends at its goal, "
            f"but trajectory {t} is not: {reason}. Give whole trips (e.g. "
            "hioc.Demonstration objects) or use gibbs_nll, which treats decisions "
            "independently."
        )

    # -- accessors
    @property
    def decisions(self) -> list[Decision]:
        """Every decision as a :class:`hioc.Decision` (built on first use)."""
        return self.arrays.decisions

    @property
    def n_decisions(self) -> int:
        """Number of decisions (observation-action pairs) ``M``."""
        return self.arrays.n_decisions

    @property
    def n_weights(self) -> int:
        """Length of ``w = (w_v; w_c)``: ``k + d``."""
        return self.n_value_features + self.n_cost_features

    def split_weights(self, w: Any) -> tuple[np.ndarray, np.ndarray]:
        """Validate ``w`` (k + d,) and split it into ``(w_v (k,), w_c (d,))``."""
        w = as_float_array(w, "w", f"({self.n_weights},)")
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
        """Split a flat per-action array (A, ...) into one array per decision."""
        return np.split(flat, self.offsets[1:-1])

    def per_trajectory(self, x: np.ndarray) -> np.ndarray:
        """Sum a per-decision array (M,) over every trajectory, shape (n_trajectories,)."""
        return np.bincount(self.trajectory_index, weights=x, minlength=self.n_trajectories)

    def prefix_sum(self, x: np.ndarray) -> np.ndarray:
        """Inclusive cumulative sum of per-decision ``x`` (M,) within every trajectory."""
        cs = np.cumsum(x)
        start = self.first_of
        before = np.where(start > 0, cs[np.maximum(start - 1, 0)], 0.0)
        return cs - before

    def suffix_sum(self, x: np.ndarray) -> np.ndarray:
        """Inclusive reverse cumulative sum of per-decision ``x`` (M,) within every trajectory."""
        pre = self.prefix_sum(x)
        last_idx = np.arange(x.size) + self.steps_to_end
        return pre[last_idx] - pre + x

    # -- evaluation
    def evaluate(self, wc: Any, *, trees: bool = True) -> Evaluation:
        """``C(o, a)``, ``J(T(o, a))`` and ``J(s_t)`` of every action and decision for ``w_c`` (d,).

        One bounded Dijkstra per (graph, goal) on the reversed graph
        (:func:`hioc.planning.partial_cost_to_go`), its limit learnt from the previous evaluation
        (nodes beyond it are not needed; if one is, the limit grows and the search reruns, so the
        values are exact). Keeps only the union of the shortest paths
        from the queried nodes (:func:`hioc.planning.path_union`), not whole trees; with
        ``trees=False`` (for the energies alone, no gradient) not even those, and the same
        ``w_c`` as the last evaluation reuses its values (exact whatever the limit, so equal to a
        new search's; e.g. a fit's callback scoring held-out data while ``w_c`` is fixed). The
        arrays are read-only.
        """
        wc = np.asarray(wc, dtype=np.float64)
        key = wc.tobytes()
        if not trees and self._last is not None and self._last[0] == key:
            ev = self._last[1]
            return Evaluation(ev.action_cost, ev.end_value, ev.node_value, [])
        graph_costs: dict[int, tuple[np.ndarray, sp.csr_matrix]] = {}
        unions: list[PathUnion] = []
        end_value = np.empty(self.n_actions_total)
        node_value = np.empty(self.n_decisions)
        for g, (graph, goal) in enumerate(self.groups):
            if id(graph) not in graph_costs:
                costs = check_costs(graph, graph.edge_costs(wc))
                graph_costs[id(graph)] = (costs, graph.reverse_adjacency(costs))
            query = self._group_query[g]
            part = partial_cost_to_go(
                graph, None, goal, query, limit=self._limits[g], adjacency=graph_costs[id(graph)][1]
            )
            # Next evaluation: a margin over this one's largest needed value.
            self._limits[g] = 1.5 * part.needed + 1e-9
            acts, decs = self._group_actions[g], self._group_decisions[g]
            end_value[acts] = part.values[self.ends[acts]]
            node_value[decs] = part.values[self.nodes[decs]]
            if trees:
                unions.append(path_union(graph, goal, part.next_node, query))
        # C(o, a): sum of edge costs along every action (edges grouped by owner).
        per_edge = np.empty(self._action_edges.size)
        for g, (graph, _goal) in enumerate(self.groups):
            sel = self._group_edges[g]
            per_edge[sel] = graph_costs[id(graph)][0][self._action_edges[sel]]
        action_cost = np.bincount(
            self._edge_owner, weights=per_edge, minlength=self.n_actions_total
        )
        for a in (action_cost, end_value, node_value):
            a.flags.writeable = False
        self._last = (key, Evaluation(action_cost, end_value, node_value, []))
        return Evaluation(action_cost, end_value, node_value, unions)

    def energies(self, ev: Evaluation, wv: np.ndarray) -> np.ndarray:
        """``E~(o, a) = w_v . f_v(o, a) + C(o, a) + J(T(o, a))`` (Eq. 2), flat (A,)."""
        value = self.value_matrix @ wv if np.size(wv) else 0.0
        return value + ev.action_cost + ev.end_value

    def cost_gradient(
        self,
        ev: Evaluation,
        c_phi: np.ndarray,
        c_tree: np.ndarray,
        node_mass: np.ndarray | None = None,
    ) -> np.ndarray:
        """Cost gradient ``sum_a c_phi_a F(phi_a) + c_tree_a F_path(T_a) + sum_i m_i F_path(s_i)``.

        ``F(phi_a)`` is the feature count of action ``a``'s edges and ``F_path(s)`` that of the
        shortest path from ``s`` to the goal (under the weights ``ev`` was evaluated at). The
        coefficients are pushed from the nodes down the tree to the goal, giving edge visit counts,
        summed over the goals of one graph, then one ``feature_counts`` per graph.

        Parameters
        ----------
        ev : Evaluation
        c_phi, c_tree : array, shape (A,)
        node_mass : array, shape (M,), optional

        Returns
        -------
        array, shape (d,)
        """
        visits_of: dict[int, tuple[Graph, np.ndarray]] = {}
        for g, (graph, _goal) in enumerate(self.groups):
            if id(graph) not in visits_of:
                visits_of[id(graph)] = (graph, np.zeros(graph.n_edges))
            visits = visits_of[id(graph)][1]
            acts = self._group_actions[g]
            tree = ev.trees[g]
            mass = np.bincount(
                tree.index(self.ends[acts]), weights=c_tree[acts], minlength=tree.size
            )
            if node_mass is not None:
                decs = self._group_decisions[g]
                mass += np.bincount(
                    tree.index(self.nodes[decs]), weights=node_mass[decs], minlength=tree.size
                )
            tree.push(mass, visits)
            sel = self._group_edges[g]
            np.add.at(visits, self._action_edges[sel], c_phi[self._edge_owner[sel]])
        grad = np.zeros(self.n_cost_features)
        for graph, visits in visits_of.values():
            grad += graph.feature_counts(visits)
        return grad


def _as_arrays(trajectories: Any) -> DecisionArrays:
    """Normalise DecisionSet's input to one :class:`DecisionArrays`."""
    if isinstance(trajectories, DecisionArrays):
        return trajectories
    if isinstance(trajectories, (Demonstration, Decision)) or not isinstance(
        trajectories, Sequence
    ):
        trajectories = [trajectories]
    if len(trajectories) == 0:
        raise InvalidDemonstrationError(
            "no demonstrations given; pass a non-empty list of Demonstrations or of decision "
            "sequences."
        )
    if all(isinstance(t, Demonstration) for t in trajectories) and all(
        t.graph is trajectories[0].graph for t in trajectories
    ):
        return DecisionArrays.from_paths(trajectories[0].graph, [t.nodes for t in trajectories])
    per_trip: list[Sequence[Decision]] = []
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
        per_trip.append(items)
    return DecisionArrays.from_decisions(per_trip)


def _split_by(labels: np.ndarray, n: int) -> list[np.ndarray]:
    """Indices of every label ``0..n-1`` in ``labels`` (sorted within each), in O(len log len)."""
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels, minlength=n)
    return np.split(order, np.cumsum(counts)[:-1])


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
