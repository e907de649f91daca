"""One IOHC NLL + gradient over all training turns on a city-sized road network, against one Dijkstra per destination.

The network is :func:`hioc.worlds.roads.grid_city` (``size = 305``: about 315,000 directed
segments, the K = 1 size of the paper's Table 1), with trips of the random-utility drivers of
:func:`hioc.worlds.roads.simulate_trips` to a pool of destinations, every step with two or more
options a training decision (the paper's training set held about 220,000 turns). Rows:

* ``network`` and ``trips``: sizes and the time to build / simulate them;
* ``compile``: building the :class:`hioc.DecisionSet` (value features evaluated once), per feature set;
* ``iohc_nll_basic``: one ``gibbs_nll(data, w)`` with the 17 Basic features and the two value
  features of Sec. 5.2 (one Dijkstra per destination, F* never materialised);
* ``iohc_nll_full``: the same with the Full features (Basic + one unique cost per segment, a sparse
  (E, 17 + N) matrix);
* ``baseline``: one plain scipy Dijkstra per destination on the same graph (no features, no
  gradient), the least any exact evaluation of Eq. 3 must do, measured in the same run; the
  ``ratio`` fields divide by it.

    hioc bench roads                        # size 305, 1,000 trips to 50 destinations
    hioc bench roads --quick                # size 12, a smoke run
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

import hioc
from hioc._validation import check_param
from hioc.bench.common import BenchResult, peak_rss_mb, timed
from hioc.worlds.roads import grid_city, road_value_features, simulate_trips

__all__ = ["Config", "run"]


@dataclass(frozen=True)
class Config:
    """Size of the road-network benchmark.

    Attributes
    ----------
    size : int
        Junctions per side of the grid city (305: the paper's K = 1 size).
    n_trips : int
        Simulated trips.
    n_destinations : int
        Pool of destination segments.
    repeats : int
        Timed calls (best reported).
    full : bool
        Also time the Full features.
    seed : int
    """

    size: int = 305
    n_trips: int = 1000
    n_destinations: int = 50
    repeats: int = 2
    full: bool = True
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """A 12 x 12 city, 30 trips (about a second)."""
        return cls(size=12, n_trips=30, n_destinations=5, repeats=1)

    def __post_init__(self) -> None:
        owner = "roads.Config"
        check_param(owner, "size", self.size, int, 3, None, closed="left")
        for name in ("n_trips", "n_destinations", "repeats"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "full", self.full, bool)
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Build the city, simulate the trips, time the NLL + gradient and the Dijkstra baseline."""
    rng = np.random.default_rng(config.seed)
    net_t = timed(lambda: grid_city(config.size, rng=rng))
    net = net_t.result
    g = net.graph
    result = BenchResult(
        "roads",
        f"IOHC NLL + gradient on grid_city({config.size}): {net.n_segments} directed segments, "
        f"{config.n_trips} trips to {config.n_destinations} destinations.",
        config,
        progress=progress,
    )
    result.add(
        "network",
        size=config.size,
        segments=net.n_segments,
        transitions=net.n_transitions,
        junctions=net.n_junctions,
        seconds=net_t.seconds,
        max_rss_mb=peak_rss_mb(),
    )
    dests = rng.choice(
        net.n_segments, size=min(config.n_destinations, net.n_segments), replace=False
    )
    trips_t = timed(
        lambda: simulate_trips(
            net, config.n_trips, rng=rng, destinations=dests, progress_bar=progress
        )
    )
    trips = trips_t.result
    steps = sum(t.segments.size - 1 for t in trips)
    result.add("trips", trips=len(trips), steps=steps, seconds=trips_t.seconds)

    vf = road_value_features(net)
    seconds = {}
    for feats in ("basic", "full") if config.full else ("basic",):
        graph = g if feats == "basic" else net.full_graph()

        def compile_data(graph=graph):
            decisions = []
            for t in trips:
                decs = [d for d in hioc.decisions_from_path(graph, t.segments) if d.n_actions >= 2]
                if decs:
                    decisions.append(decs)
            return hioc.DecisionSet(decisions, vf)

        comp = timed(compile_data)
        data = comp.result
        result.add(
            "compile",
            features=feats,
            decisions=data.n_decisions,
            actions=data.n_actions_total,
            goals=len(np.unique([t.destination for t in trips])),
            cost_features=data.n_cost_features,
            seconds=comp.seconds,
        )
        w = np.concatenate([[0.5, 0.5], np.full(data.n_cost_features, 1.0)])
        nll = timed(lambda data=data, w=w: hioc.gibbs_nll(data, w), repeats=config.repeats)
        nll_peak = timed(lambda data=data, w=w: hioc.gibbs_nll(data, w), trace_memory=True)
        loss, grad = nll.result
        seconds[feats] = nll.seconds
        result.add(
            f"iohc_nll_{feats}",
            decisions=data.n_decisions,
            seconds=nll.seconds,
            per_decision_us=1e6 * nll.seconds / data.n_decisions,
            peak_traced_mb=nll_peak.peak_mb,
            loss=float(loss),
            grad_norm=float(np.linalg.norm(grad)),
            max_rss_mb=peak_rss_mb(),
        )
        del data, comp

    # Baseline: one plain Dijkstra per destination on the same graph and costs.
    adj = g.reverse_adjacency(g.edge_costs(np.ones(g.n_features)))
    goals = np.unique([t.destination for t in trips])

    def baseline() -> None:
        for goal in goals:
            dijkstra(adj, directed=True, indices=int(goal), return_predecessors=True)

    base = timed(baseline, repeats=config.repeats, trace_memory=True)
    result.add(
        "baseline",
        what="scipy dijkstra per destination",
        goals=int(goals.size),
        seconds=base.seconds,
        peak_traced_mb=base.peak_mb,
        ratio_basic=seconds["basic"] / base.seconds,
        ratio_full=seconds["full"] / base.seconds if "full" in seconds else None,
        max_rss_mb=peak_rss_mb(),
    )
    return result
