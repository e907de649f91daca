"""The checks of :class:`hioc.decisions.DecisionArrays`: every field, vectorised.

:func:`check_decision_arrays` is ``DecisionArrays.__post_init__``: it normalises the fields
(read-only int64 arrays, a tuple of graphs) and raises :class:`hioc.InvalidDemonstrationError`
naming the first bad value, as strictly as :class:`hioc.Decision` checks one decision.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hioc.errors import InvalidDemonstrationError
from hioc.graph import Graph

__all__ = ["check_consecutive", "check_decision_arrays", "concat_ranges"]


def check_decision_arrays(arr: Any) -> None:
    """Validate and normalise the fields of the DecisionArrays ``arr``; set its ``ends``."""
    graphs = tuple(arr.graphs) if isinstance(arr.graphs, Sequence) else (arr.graphs,)
    if not graphs or not all(isinstance(g, Graph) for g in graphs):
        raise InvalidDemonstrationError(
            f"DecisionArrays needs one or more hioc.Graph objects; got {arr.graphs!r}."
        )
    object.__setattr__(arr, "graphs", graphs)
    ints = {}
    for name in (
        "graph_index goal node chosen trajectory offsets edge_offsets edges history "
        "history_start history_stop"
    ).split():
        a = np.asarray(getattr(arr, name))
        if a.ndim != 1 or (a.size and not np.issubdtype(a.dtype, np.integer)):
            raise InvalidDemonstrationError(
                f"DecisionArrays.{name} must be a 1-D integer array; got shape {a.shape} and "
                f"dtype {a.dtype}."
            )
        a = a.astype(np.int64)
        a.flags.writeable = False
        ints[name] = a
        object.__setattr__(arr, name, a)
    m = ints["node"].size
    if m == 0:
        raise InvalidDemonstrationError("DecisionArrays holds no decisions; give at least one.")
    for name in "graph_index goal chosen trajectory history_start history_stop".split():
        if ints[name].size != m:
            raise InvalidDemonstrationError(
                f"DecisionArrays.{name} has {ints[name].size} entries for {m} decisions."
            )
    _check_offsets("offsets", ints["offsets"], m, None)
    n_act = int(ints["offsets"][-1])
    _check_offsets("edge_offsets", ints["edge_offsets"], n_act, ints["edges"].size)
    gi = ints["graph_index"]
    if gi.min() < 0 or gi.max() >= len(graphs):
        raise InvalidDemonstrationError(
            f"DecisionArrays.graph_index must lie in 0..{len(graphs) - 1}; got "
            f"{int(gi.min())}..{int(gi.max())}."
        )
    d = graphs[0].n_features
    if any(g.n_features != d for g in graphs):
        raise InvalidDemonstrationError(
            f"all graphs must share one cost-feature space; got "
            f"{sorted({g.n_features for g in graphs})} features."
        )
    if arr.info is not None:
        info = tuple(arr.info)
        if len(info) != m:
            raise InvalidDemonstrationError(
                f"DecisionArrays.info has {len(info)} entries for {m} decisions."
            )
        object.__setattr__(arr, "info", info)
    ends = np.empty(n_act, dtype=np.int64)
    for k, g in enumerate(graphs):
        _check_graph_part(arr, k, g, ends)
    ends.flags.writeable = False
    object.__setattr__(arr, "ends", ends)
    sizes = np.diff(ints["offsets"])
    chosen = ints["chosen"]
    bad = np.flatnonzero((chosen < 0) | (chosen >= sizes))
    if bad.size:
        i = int(bad[0])
        raise InvalidDemonstrationError(
            f"the demonstrated action index {int(chosen[i])} of decision {i} (at node "
            f"{int(arr.node[i])}) is not in its action set of {int(sizes[i])} actions "
            f"(indices 0..{int(sizes[i]) - 1}); add the taken action to the candidates."
        )
    check_consecutive(ints["trajectory"])


def check_consecutive(traj: np.ndarray) -> None:
    """Raise unless the decisions of every trajectory label are consecutive in ``traj`` (M,)."""
    if traj.size > 1:
        change = np.flatnonzero(traj[1:] != traj[:-1])
        if np.unique(traj[np.concatenate([[0], change + 1])]).size != change.size + 1:
            raise InvalidDemonstrationError(
                "the decisions of one trajectory must be consecutive in DecisionArrays; sort "
                "them by trajectory."
            )


def _check_graph_part(arr: Any, k: int, g: Graph, ends: np.ndarray) -> None:
    """Validate the decisions on graph ``k`` and write their actions' ends into ``ends``."""
    dec = np.flatnonzero(arr.graph_index == k)
    if dec.size == 0:
        return
    where = f" (graph {k})" if len(arr.graphs) > 1 else ""
    for name in ("goal", "node"):
        v = getattr(arr, name)[dec]
        bad = np.flatnonzero((v < 0) | (v >= g.n_nodes))
        if bad.size:
            i = int(dec[bad[0]])
            raise InvalidDemonstrationError(
                f"the {name} {int(v[bad[0]])} of decision {i}{where} is not a node of the "
                f"graph (ids 0..{g.n_nodes - 1})."
            )
    at_goal = dec[arr.node[dec] == arr.goal[dec]]
    if at_goal.size:
        i = int(at_goal[0])
        raise InvalidDemonstrationError(
            f"decision {i} stands at its goal node {int(arr.goal[i])}, which has nothing to "
            "decide (the goal is absorbing); drop it or end the trip one step earlier."
        )
    sizes = np.diff(arr.offsets)
    empty = dec[sizes[dec] == 0]
    if empty.size:
        i = int(empty[0])
        raise InvalidDemonstrationError(
            f"the action set of decision {i} at node {int(arr.node[i])} is empty; every "
            "decision needs at least one candidate action, e.g. the node's out-edges."
        )
    acts = concat_ranges(arr.offsets[dec], arr.offsets[dec + 1])
    act_dec = np.repeat(dec, sizes[dec])
    lo, hi = arr.edge_offsets[acts], arr.edge_offsets[acts + 1]
    where_edges = concat_ranges(lo, hi)
    e = arr.edges[where_edges]
    owner = np.repeat(np.arange(acts.size), hi - lo)
    bad = np.flatnonzero((e < 0) | (e >= g.n_edges))
    if bad.size:
        i = int(act_dec[owner[bad[0]]])
        raise InvalidDemonstrationError(
            f"an action of decision {i} at node {int(arr.node[i])}{where} holds edge id "
            f"{int(e[bad[0]])} outside 0..{g.n_edges - 1}."
        )
    heads, tails = g.heads[e], g.tails[e]
    pos_first = np.concatenate([[0], np.cumsum(hi - lo)[:-1]])
    wrong_start = np.flatnonzero(tails[pos_first] != arr.node[act_dec])
    if wrong_start.size:
        a = int(wrong_start[0])
        i = int(act_dec[a])
        raise InvalidDemonstrationError(
            f"action {int(acts[a] - arr.offsets[i])} of decision {i} starts with edge "
            f"{int(e[pos_first[a]])} from node {int(tails[pos_first[a]])}, not from the "
            f"current node {int(arr.node[i])}."
        )
    inner = np.ones(e.size, dtype=bool)
    inner[np.cumsum(hi - lo) - 1] = False  # last edge of every action
    step = np.flatnonzero(inner)
    broken = step[heads[step] != tails[step + 1]]
    if broken.size:
        i = int(act_dec[owner[broken[0]]])
        raise InvalidDemonstrationError(
            f"an action of decision {i} at node {int(arr.node[i])} is not a path: its "
            f"edges are not consecutive at edge {int(e[broken[0]])}."
        )
    through = step[heads[step] == arr.goal[act_dec[owner[step]]]]
    if through.size:
        i = int(act_dec[owner[through[0]]])
        raise InvalidDemonstrationError(
            f"an action of decision {i} at node {int(arr.node[i])} passes through the goal "
            f"{int(arr.goal[i])} before its end; the goal is absorbing, so the trip ends "
            "there: cut the action at the goal."
        )
    ends[acts] = heads[np.cumsum(hi - lo) - 1]
    hs, he = arr.history_start[dec], arr.history_stop[dec]
    bad = np.flatnonzero((hs < 0) | (he <= hs) | (he > arr.history.size))
    if bad.size:
        i = int(dec[bad[0]])
        raise InvalidDemonstrationError(
            f"the history of decision {i} is the empty or out-of-range slice "
            f"{int(hs[bad[0]])}:{int(he[bad[0]])} of {arr.history.size} stored nodes; every "
            "decision's history must end with its current node."
        )
    if np.any(arr.history[he - 1] != arr.node[dec]):
        i = int(dec[np.flatnonzero(arr.history[he - 1] != arr.node[dec])[0]])
        raise InvalidDemonstrationError(
            f"the history of decision {i} ends at node "
            f"{int(arr.history[arr.history_stop[i] - 1])}, not at its current node "
            f"{int(arr.node[i])}."
        )
    h = arr.history[concat_ranges(hs, he)]
    if h.size and (h.min() < 0 or h.max() >= g.n_nodes):
        raise InvalidDemonstrationError(
            f"a history{where} holds a node outside 0..{g.n_nodes - 1}."
        )


def concat_ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Concatenated ``arange(lo[k], hi[k])`` for every k, vectorised (``hi >= lo``)."""
    lo = np.asarray(lo, dtype=np.int64)
    n = np.asarray(hi, dtype=np.int64) - lo
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(n)[:-1]])
    return np.arange(total, dtype=np.int64) - np.repeat(starts - lo, n)


def _check_offsets(name: str, off: np.ndarray, n: int, total: int | None) -> None:
    if off.size != n + 1 or off[0] != 0 or np.any(np.diff(off) < 0):
        raise InvalidDemonstrationError(
            f"DecisionArrays.{name} must be non-decreasing offsets of length {n + 1} starting at 0."
        )
    if total is not None and off[-1] != total:
        raise InvalidDemonstrationError(
            f"DecisionArrays.{name} ends at {int(off[-1])} but there are {total} entries."
        )
