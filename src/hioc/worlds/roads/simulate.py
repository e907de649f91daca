"""Simulated drivers: random-utility route choice that is not one of hioc's models.

Every trip has an origin segment, a destination segment and a driver type. At the start of the trip
the driver perceives the travel time of every segment with independent multiplicative noise,

    c(s -> s') = time(s') * factor[class(s')] * exp(sigma * z_s' - sigma^2 / 2) + penalty[turn]

``z ~ N(0, 1)`` i.i.d. per segment and per trip (``exp(...)`` has mean 1), and drives the shortest
path from origin to destination under these perceived costs (a random-utility model with one
noise draw per trip, solved with scipy's Dijkstra). Driver types differ in how they like road
classes and in their turn penalties (seconds). None of this is a Gibbs, IOHC or MaxEnt model:
those are fitted to the trips afterwards and compared with the simulator's own prediction.

The oracle (:func:`oracle_turn_probabilities`) is the simulator's next-segment distribution for a
driver of known type at a segment, given the destination, estimated by Monte Carlo over fresh noise
draws (one Dijkstra from the destination per draw gives the next segment at *every* segment). It
conditions on what the simulator knows apart from the trip's noise draw (the driver's type, hidden
from the models); it does not condition on the trip so far, which carries a little information about
that draw, so a model using history could in principle beat it by a small margin.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from hioc._progress import progress
from hioc._validation import check_param
from hioc.errors import InvalidParameterError, NoPathError
from hioc.worlds.roads.network import RoadNetwork, check_segment
from hioc.worlds.roads.tags import ROAD_CLASSES, TURN_TYPES

__all__ = [
    "DEFAULT_DRIVERS",
    "DriverType",
    "Trip",
    "oracle_turn_probabilities",
    "perceived_costs",
    "route",
    "simulate_trips",
]


@dataclass(frozen=True)
class DriverType:
    """A kind of driver: road-class preferences, turn penalties and perception noise.

    Parameters
    ----------
    name : str
    class_factor : tuple of float, length 8
        Multiplier of the travel time on each road class of :data:`ROAD_CLASSES` (below 1: liked).
    turn_penalty_s : tuple of float, length 4
        Seconds added for each turn type of :data:`TURN_TYPES` (straight, right, left, U-turn).
    noise : float
        Standard deviation ``sigma`` of the log-normal perception noise per segment and trip.
    share : float
        Relative frequency of this type among trips.
    """

    name: str
    class_factor: tuple[float, ...]
    turn_penalty_s: tuple[float, float, float, float]
    noise: float = 0.3
    share: float = 1.0

    def __post_init__(self) -> None:
        if len(self.class_factor) != len(ROAD_CLASSES) or min(self.class_factor) <= 0:
            raise InvalidParameterError(
                f"class_factor of driver {self.name!r} must hold {len(ROAD_CLASSES)} positive "
                f"factors (one per road class {ROAD_CLASSES}); got {self.class_factor}."
            )
        if len(self.turn_penalty_s) != len(TURN_TYPES) or min(self.turn_penalty_s) < 0:
            raise InvalidParameterError(
                f"turn_penalty_s of driver {self.name!r} must hold {len(TURN_TYPES)} non-negative "
                f"penalties ({TURN_TYPES}); got {self.turn_penalty_s}."
            )
        if not self.noise >= 0 or not self.share > 0:
            raise InvalidParameterError(
                f"driver {self.name!r} needs noise >= 0 and share > 0; got {self.noise}, "
                f"{self.share}."
            )


#: Three kinds of driver: arterial-road lovers, plain time minimisers, left-turn avoiders.
DEFAULT_DRIVERS: tuple[DriverType, ...] = (
    DriverType(
        "arterial",
        (0.6, 0.65, 0.75, 0.85, 1.0, 1.6, 1.5, 0.9),
        (0.0, 4.0, 10.0, 60.0),
        noise=0.3,
        share=0.4,
    ),
    DriverType("direct", (1.0,) * 8, (0.0, 2.0, 5.0, 40.0), noise=0.35, share=0.35),
    DriverType(
        "left-averse",
        (0.9, 0.9, 0.9, 1.0, 1.0, 1.2, 1.2, 1.0),
        (0.0, 3.0, 30.0, 90.0),
        noise=0.3,
        share=0.25,
    ),
)


@dataclass(frozen=True, eq=False)
class Trip:
    """One simulated (or observed) trip.

    Attributes
    ----------
    segments : array of int, shape (T + 1,)
        Directed segments driven, origin first, destination last.
    driver : int
        Index of the driver type (-1 if unknown).
    """

    segments: np.ndarray
    driver: int = -1

    @property
    def origin(self) -> int:
        """First segment."""
        return int(self.segments[0])

    @property
    def destination(self) -> int:
        """Last segment."""
        return int(self.segments[-1])


def perceived_costs(
    network: RoadNetwork, driver: DriverType, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Perceived cost (seconds) of every transition for one noise draw, shape (E,).

    With ``rng=None`` the noise-free costs (the driver's mean perception of time).
    """
    g = network.graph
    seg_cost = network.travel_time_s * np.asarray(driver.class_factor)[network.road_class]
    if rng is not None and driver.noise > 0:
        z = rng.standard_normal(network.n_segments)
        seg_cost = seg_cost * np.exp(driver.noise * z - 0.5 * driver.noise**2)
    return seg_cost[g.heads] + np.asarray(driver.turn_penalty_s)[network.turn]


def route(network: RoadNetwork, costs: np.ndarray, origin: int, destination: int) -> np.ndarray:
    """Shortest path of directed segments from ``origin`` to ``destination``, shape (T + 1,).

    Raises
    ------
    NoPathError
        If the destination cannot be reached from the origin (one-way streets, a disconnected part).
    """
    origin = check_segment(network, origin, "origin")
    destination = check_segment(network, destination, "destination")
    g = network.graph
    adj = sp.csr_matrix((costs, g.heads, g.indptr), shape=(g.n_nodes, g.n_nodes))
    dist, pred = dijkstra(adj, directed=True, indices=origin, return_predecessors=True)
    if not np.isfinite(dist[destination]):
        raise NoPathError(
            f"destination segment {destination} cannot be reached from origin segment {origin} "
            "(one-way streets or a disconnected part of the network); pick another pair, or build "
            "the network with largest_component=True."
        )
    path = [destination]
    while path[-1] != origin:
        path.append(int(pred[path[-1]]))
    return np.asarray(path[::-1], dtype=np.int64)


def simulate_trips(
    network: RoadNetwork,
    n_trips: int,
    *,
    rng: np.random.Generator,
    drivers: Sequence[DriverType] = DEFAULT_DRIVERS,
    destinations: np.ndarray | None = None,
    min_decisions: int = 2,
    max_tries: int = 100,
    progress_bar: bool = False,
) -> list[Trip]:
    """Simulate trips of random-utility drivers.

    Parameters
    ----------
    network : RoadNetwork
    n_trips : int
    rng : numpy.random.Generator
    drivers : sequence of DriverType
        Drawn in proportion to their ``share``.
    destinations : array of int, optional
        Pool of destination segments, drawn uniformly (default: every segment). A small pool (taxi
        stands, popular places) keeps the number of goals, and so the cost of fitting, small.
    min_decisions : int
        Keep only trips with at least this many turn decisions (see
        :attr:`RoadNetwork.decision_segments`); origins are redrawn otherwise.
    max_tries : int
        Redraws per trip before giving up, at least 1.

    Raises
    ------
    InvalidParameterError
        For an ``n_trips``, ``min_decisions`` or ``max_tries`` out of range, no drivers, or an empty
        or out-of-range ``destinations``.
    NoPathError
        If no acceptable trip is found in ``max_tries`` draws.

    Returns
    -------
    list of Trip
    """
    owner = "simulate_trips"
    check_param(owner, "n_trips", n_trips, int, 1, None, closed="left")
    check_param(owner, "min_decisions", min_decisions, int, 0, None, closed="left")
    check_param(owner, "max_tries", max_tries, int, 1, None, closed="left")
    shares = np.array([d.share for d in drivers], dtype=np.float64)
    if shares.size == 0:
        raise InvalidParameterError("drivers must hold at least one DriverType.")
    if destinations is None:
        pool = np.arange(network.n_segments)
    else:
        pool = np.asarray(destinations).ravel()
        if pool.size == 0:
            raise InvalidParameterError(
                "destinations is empty; give at least one destination segment, or None for "
                "every segment of the network."
            )
        if not np.issubdtype(pool.dtype, np.integer) or pool.min() < 0:
            bad = pool[0] if not np.issubdtype(pool.dtype, np.integer) else pool.min()
            raise InvalidParameterError(
                f"destinations must be segment ids (ints in [0, {network.n_segments})); got "
                f"{bad!r}."
            )
        if pool.max() >= network.n_segments:
            raise InvalidParameterError(
                f"destination segment {int(pool.max())} is not a segment of the network, which has "
                f"{network.n_segments}; use ids in [0, {network.n_segments})."
            )
    decision = network.decision_segments
    trips: list[Trip] = []
    for _ in progress(range(n_trips), total=n_trips, desc="simulating trips", enabled=progress_bar):
        for _try in range(max_tries):
            k = int(rng.choice(shares.size, p=shares / shares.sum()))
            dest = int(pool[rng.integers(pool.size)])
            origin = int(rng.integers(network.n_segments))
            if origin == dest:
                continue
            costs = perceived_costs(network, drivers[k], rng)
            try:
                path = route(network, costs, origin, dest)
            except NoPathError:
                continue
            if int(decision[path[:-1]].sum()) >= min_decisions:
                trips.append(Trip(path, k))
                break
        else:
            raise NoPathError(
                f"no trip with {min_decisions} or more turn decisions found in {max_tries} draws; "
                "the network is too small or too fragmented. Lower min_decisions or use a larger "
                "extract."
            )
    return trips


def oracle_turn_probabilities(
    network: RoadNetwork,
    driver: DriverType,
    destination: int,
    *,
    n_samples: int,
    rng: np.random.Generator,
    smoothing: float = 0.5,
) -> np.ndarray:
    """The simulator's probability of every transition given its tail segment, shape (E,).

    Monte Carlo over ``n_samples`` perception-noise draws: each draw's shortest-path tree to
    ``destination`` (one reverse Dijkstra) names the next segment at every segment. Counts are
    smoothed by ``smoothing`` per option, so no option of a segment gets probability 0.

    Raises
    ------
    InvalidParameterError
        If ``n_samples`` is not an int >= 1 or ``smoothing`` not a float >= 0.
    """
    check_param("oracle_turn_probabilities", "n_samples", n_samples, int, 1, None, closed="left")
    check_param("oracle_turn_probabilities", "smoothing", smoothing, float, 0, None, closed="left")
    destination = check_segment(network, destination, "destination")
    g = network.graph
    rev_indptr, rev_edges, rev_tails = g.reverse
    counts = np.zeros(g.n_edges)
    nodes = np.arange(g.n_nodes)
    for _ in range(n_samples):
        c = perceived_costs(network, driver, rng)
        adj = sp.csr_matrix((c[rev_edges], rev_tails, rev_indptr), shape=(g.n_nodes, g.n_nodes))
        _, pred = dijkstra(adj, directed=True, indices=destination, return_predecessors=True)
        has = pred >= 0
        counts[g.edge_ids(nodes[has], pred[has])] += 1.0
    totals = np.bincount(g.tails, weights=counts, minlength=g.n_nodes)
    denom = (totals + smoothing * g.out_degree)[g.tails]
    # Rows with no count (the goal, segments that cannot reach it) stay 0.
    return np.divide(counts + smoothing, denom, out=np.zeros(g.n_edges), where=denom > 0)
