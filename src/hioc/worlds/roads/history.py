"""Trip history: the size of history-augmented MDPs (Table 1) and the decisions of trips.

An MDP whose state is the driver's last ``K`` segments has one state per sequence of ``K`` directed
segments that can be driven in a row, i.e. per walk of ``K - 1`` transitions in the segment graph.
With ``A`` the (N, N) transition matrix, that number is ``1^T A^(K-1) 1`` (K = 1 gives the number of
segments, K = 2 the number of transitions), computed with K - 1 sparse matrix-vector products.

IOHC avoids that growth: it keeps the K = 1 MDP for the cost-to-go and adds *value features* of the
trip so far to every candidate next segment (paper 000, Sec. 5.2; :mod:`hioc.value_features` has
them, and :func:`road_value_features` wires them to a :class:`RoadNetwork`).

:func:`trip_steps` flattens trips into their decisions (a :class:`hioc.decisions.DecisionArrays`:
segment, goal, candidate turns, choice, the trip so far), the common ground on which every model's
next-segment probabilities are scored and on which Gibbs / IOHC are fitted;
:func:`road_value_features` gives the two value features of Sec. 5.2 for them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hioc._validation import check_param
from hioc.decisions import DecisionArrays
from hioc.errors import InvalidParameterError
from hioc.value_features import RevisitedIntersection, RevisitedSegment, StackedValueFeatures
from hioc.worlds.roads.network import RoadNetwork
from hioc.worlds.roads.tags import UTURN

__all__ = ["count_history_states", "road_value_features", "trip_steps", "turn_decisions"]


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
    check_param("count_history_states", "k_max", k_max, int, 1, None, closed="left")
    g = network.graph
    keep = np.ones(g.n_edges, bool) if u_turns else network.turn != UTURN
    adj = g.adjacency(keep.astype(np.int64))  # stored zeros: the left-out U-turns count 0
    walks = np.ones(g.n_nodes, dtype=np.int64)  # walks ending at each segment
    counts = [int(walks.sum())]
    for _ in range(k_max - 1):
        walks = adj.T @ walks
        counts.append(int(walks.sum()))
    return counts


def trip_steps(network: RoadNetwork, trips: Sequence[np.ndarray]) -> DecisionArrays:
    """Every step of every trip as a decision among the next segments, in flat arrays.

    The common record on which every model's next-segment probabilities are scored and which
    :class:`hioc.GibbsIOC` fits (:class:`hioc.decisions.DecisionArrays`): step ``i`` leaves segment
    ``node[i]`` of trip ``trajectory[i]`` towards ``goal[i]`` (the trip's last segment); its
    candidates are the turns ``edges[offsets[i]:offsets[i + 1]]`` (one edge per action) and
    ``chosen[i]`` is the position of the turn taken. Turns whose segment cannot reach the goal are
    left out (none on the strongly connected networks :func:`read_osm` builds).

    Parameters
    ----------
    network : RoadNetwork
    trips : sequence of array of int, each shape (T + 1,)
        Directed-segment sequences (validated with :meth:`RoadNetwork.check_trip`).

    Returns
    -------
    DecisionArrays
        Trajectory labels ``0..len(trips) - 1``; :func:`turn_decisions` marks the turn decisions.
    """
    if len(trips) == 0:
        raise InvalidParameterError("trips is empty; give at least one trip.")
    checked = [network.check_trip(seq, name=f"trip {t}") for t, seq in enumerate(trips)]
    return DecisionArrays.from_paths(network.graph, checked)


def turn_decisions(network: RoadNetwork, steps: DecisionArrays) -> np.ndarray:
    """Bool (M,): which steps are turn decisions (at an intersection with two or more options)."""
    return network.decision_segments[steps.node]


def road_value_features(network: RoadNetwork) -> StackedValueFeatures:
    """The two value features of Sec. 5.2 on ``network``'s segment graph (vectorised).

    Column 0, "has the driver already driven on this road segment on this trip?" (either
    direction, so a U-turn counts: :class:`RevisitedSegment` over :attr:`RoadNetwork.road`), and
    column 1, "does this segment lead to an intersection already met on this trip?" (its end
    junction is the end of a segment of the history: :class:`RevisitedIntersection` over
    :attr:`RoadNetwork.end`).
    """
    return StackedValueFeatures(RevisitedSegment(network.road), RevisitedIntersection(network.end))
