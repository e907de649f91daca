"""Trip history: the size of history-augmented MDPs (Table 1) and the decisions of trips.

An MDP whose state is the driver's last ``K`` segments has one state per sequence of ``K`` directed
segments that can be driven in a row, i.e. per walk of ``K - 1`` transitions in the segment graph.
With ``A`` the (N, N) transition matrix, that number is ``1^T A^(K-1) 1`` (K = 1 gives the number of
segments, K = 2 the number of transitions), computed with K - 1 sparse matrix-vector products.

IOHC avoids that growth: it keeps the K = 1 MDP for the cost-to-go and adds *value features* of the
trip so far to every candidate next segment (paper 000, Sec. 5.2; :mod:`hioc.value_features` has
them, and :func:`hioc.experiments.taxi.road_value_features` wires them to a :class:`RoadNetwork`).

:func:`trip_steps` flattens trips into their decisions (state, goal, candidates, choice), the common
ground on which every model's next-segment probabilities are scored.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hioc.errors import InvalidParameterError
from hioc.worlds.roads.network import UTURN, RoadNetwork

__all__ = ["TripSteps", "count_history_states", "trip_steps"]


def count_history_states(
    network: RoadNetwork, k_max: int = 5, *, u_turns: bool = True
) -> list[int]:
    """Number of states of the MDP whose state is the last K segments, for K = 1..k_max (Table 1).

    Parameters
    ----------
    network : RoadNetwork
    k_max : int
    u_turns : bool
        Count sequences that contain U-turns (True) or only those without.

    Returns
    -------
    list of int, length k_max
        ``counts[K - 1]`` = number of drivable sequences of K directed segments.
    """
    if not isinstance(k_max, int | np.integer) or k_max < 1:
        raise InvalidParameterError(f"k_max must be a positive int; got {k_max!r}.")
    g = network.graph
    keep = np.ones(g.n_edges, bool) if u_turns else network.turn != UTURN
    adj = sp.csr_matrix(
        (np.ones(int(keep.sum()), dtype=np.int64), (g.tails[keep], g.heads[keep])),
        shape=(g.n_nodes, g.n_nodes),
    )
    walks = np.ones(g.n_nodes, dtype=np.int64)  # walks ending at each segment
    counts = [int(walks.sum())]
    for _ in range(k_max - 1):
        walks = adj.T @ walks
        counts.append(int(walks.sum()))
    return counts


@dataclass(frozen=True, eq=False)
class TripSteps:
    """The decisions of a set of trips, flattened, with their candidate actions.

    Step ``i`` is leaving segment ``s = state[i]`` of trip ``trip[i]`` towards ``goal[i]``; its
    candidate next segments are the graph edges ``graph.indptr[s]:graph.indptr[s + 1]``, listed in
    ``cand_edge[ptr[i]:ptr[i + 1]]``, and ``chosen[i]`` is the position of the segment actually
    driven within that slice.

    Attributes
    ----------
    trip, state, goal, chosen : array of int, shape (M,)
    decision : array of bool, shape (M,)
        Whether the step is a turn decision (at an intersection with two or more options).
    ptr : array of int, shape (M + 1,)
    cand_edge : array of int, shape (K,)
    """

    trip: np.ndarray
    state: np.ndarray
    goal: np.ndarray
    chosen: np.ndarray
    decision: np.ndarray
    ptr: np.ndarray
    cand_edge: np.ndarray

    @property
    def n_steps(self) -> int:
        """Number of steps M."""
        return int(self.state.size)

    @property
    def n_options(self) -> np.ndarray:
        """Number of candidates of every step, shape (M,)."""
        return np.diff(self.ptr)

    @property
    def chosen_edge(self) -> np.ndarray:
        """Graph edge taken at every step, shape (M,)."""
        return self.cand_edge[self.ptr[:-1] + self.chosen]

    def subset(self, mask: np.ndarray) -> TripSteps:
        """The steps where ``mask`` (M,) is True."""
        idx = np.flatnonzero(mask)
        counts = self.n_options[idx]
        new_ptr = np.concatenate([[0], np.cumsum(counts)])
        src = np.repeat(self.ptr[idx], counts) + (
            np.arange(new_ptr[-1]) - np.repeat(new_ptr[:-1], counts)
        )
        return TripSteps(
            self.trip[idx],
            self.state[idx],
            self.goal[idx],
            self.chosen[idx],
            self.decision[idx],
            new_ptr,
            self.cand_edge[src],
        )


def trip_steps(network: RoadNetwork, trips: Sequence[np.ndarray]) -> TripSteps:
    """Every step of every trip with its candidates.

    Parameters
    ----------
    network : RoadNetwork
    trips : sequence of array of int, each shape (T + 1,)
        Directed-segment sequences (validated with :meth:`RoadNetwork.check_trip`).

    Returns
    -------
    TripSteps
    """
    g = network.graph
    decision_seg = network.decision_segments
    cols: dict[str, list] = {k: [] for k in ("trip", "state", "goal", "chosen", "decision", "n")}
    cand: list[np.ndarray] = []
    for t, seq in enumerate(trips):
        seq = network.check_trip(seq, name=f"trip {t}")
        states = seq[:-1]
        edges = g.edge_ids(states, seq[1:])
        lo, hi = g.indptr[states], g.indptr[states + 1]
        cand.append(np.concatenate([np.arange(a, b) for a, b in zip(lo, hi, strict=True)]))
        cols["trip"].append(np.full(states.size, t))
        cols["state"].append(states)
        cols["goal"].append(np.full(states.size, seq[-1]))
        cols["chosen"].append(edges - lo)
        cols["decision"].append(decision_seg[states])
        cols["n"].append(hi - lo)
    if not cand:
        raise InvalidParameterError("trips is empty; give at least one trip.")
    flat = {k: np.concatenate(v) for k, v in cols.items()}
    return TripSteps(
        trip=flat["trip"].astype(np.int64),
        state=flat["state"].astype(np.int64),
        goal=flat["goal"].astype(np.int64),
        chosen=flat["chosen"].astype(np.int64),
        decision=flat["decision"].astype(bool),
        ptr=np.concatenate([[0], np.cumsum(flat["n"])]).astype(np.int64),
        cand_edge=np.concatenate(cand).astype(np.int64),
    )
