"""Benchmark: one IOHC NLL + gradient over all training turns on a city-sized road network.

The network is :func:`hioc.worlds.roads.grid_city` (``--size 305``: about 315,000 directed segments,
the K = 1 size of the paper's Table 1), with trips of the random-utility drivers of
:func:`hioc.worlds.roads.simulate_trips` to a pool of destinations, every step with two or more
options a training decision (the paper's training set held about 220,000 turns). Prints JSON lines:

* ``network`` and ``trips``: sizes and the time to build / simulate them;
* ``compile``: building the :class:`hioc.gibbs.DecisionSet` (value features evaluated once);
* ``iohc_nll_basic``: one ``gibbs_nll(data, w)`` with the 17 Basic features and the two value
  features of Sec. 5.2 (one Dijkstra per destination, F* never materialised);
* ``iohc_nll_full``: the same with the Full features (Basic + one unique cost per segment, a sparse
  (E, 17 + N) matrix);
* ``baseline``: one plain scipy Dijkstra per destination on the same graph (no features, no
  gradient), the least any exact evaluation of Eq. 3 must do, measured in the same run; the
  ``ratio`` fields divide by it.

Peak memory: tracemalloc's peak during each timed call (numpy buffers) and the process's maximum
resident set size. Run ``python benchmarks/bench_roads.py`` (``--quick`` for a small smoke run).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
import tracemalloc

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from hioc.experiments.taxi import road_value_features
from hioc.gibbs import DecisionSet, decisions_from_path, gibbs_nll
from hioc.worlds.roads import grid_city, simulate_trips


def emit(**record) -> None:
    """Print one JSON line (with the process's peak RSS so far)."""
    record["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(record), flush=True)


def timed(fn, *args, repeat: int = 1):
    """(result, best seconds of ``repeat`` calls, tracemalloc peak bytes of the last call)."""
    best = np.inf
    result = None
    for _ in range(repeat):
        tracemalloc.start()
        t0 = time.perf_counter()
        result = fn(*args)
        best = min(best, time.perf_counter() - t0)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return result, best, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=305, help="junctions per side of the city")
    parser.add_argument("--trips", type=int, default=1000)
    parser.add_argument("--destinations", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--no-full", action="store_true", help="skip the Full-feature timing")
    parser.add_argument("--quick", action="store_true", help="small smoke run (size 40)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.quick:
        args.size, args.trips, args.destinations, args.repeat = 40, 60, 10, 1
    rng = np.random.default_rng(args.seed)

    t0 = time.perf_counter()
    net = grid_city(args.size, rng=rng)
    g = net.graph
    emit(
        step="network",
        size=args.size,
        segments=net.n_segments,
        transitions=net.n_transitions,
        junctions=net.n_junctions,
        seconds=time.perf_counter() - t0,
    )

    t0 = time.perf_counter()
    dests = rng.choice(net.n_segments, size=args.destinations, replace=False)
    trips = simulate_trips(net, args.trips, rng=rng, destinations=dests)
    steps = sum(t.segments.size - 1 for t in trips)
    emit(step="trips", trips=len(trips), steps=steps, seconds=time.perf_counter() - t0)

    vf = road_value_features(net)
    results = {}
    for feats in ("basic", "full"):
        if feats == "full" and args.no_full:
            continue
        graph = g if feats == "basic" else net.full_graph()
        t0 = time.perf_counter()
        decisions = []
        for t in trips:
            decs = [d for d in decisions_from_path(graph, t.segments) if d.n_actions >= 2]
            if decs:
                decisions.append(decs)
        data = DecisionSet(decisions, vf)
        emit(
            step="compile",
            features=feats,
            decisions=data.n_decisions,
            actions=data.n_actions_total,
            goals=len(np.unique([t.destination for t in trips])),
            cost_features=data.n_cost_features,
            seconds=time.perf_counter() - t0,
        )
        w = np.concatenate([[0.5, 0.5], np.full(data.n_cost_features, 1.0)])
        (loss, grad), sec, peak = timed(gibbs_nll, data, w, repeat=args.repeat)
        results[feats] = sec
        emit(
            step=f"iohc_nll_{feats}",
            decisions=data.n_decisions,
            seconds=sec,
            per_decision_us=1e6 * sec / data.n_decisions,
            peak_traced_mb=peak / 2**20,
            loss=float(loss),
            grad_norm=float(np.linalg.norm(grad)),
        )

    # Baseline: one plain Dijkstra per destination on the same graph and costs.
    costs = g.edge_costs(np.ones(g.n_features))
    rev_indptr, rev_edges, rev_tails = g.reverse
    adj = sp.csr_matrix((costs[rev_edges], rev_tails, rev_indptr), shape=(g.n_nodes,) * 2)
    goals = np.unique([t.destination for t in trips])

    def baseline() -> None:
        for goal in goals:
            dijkstra(adj, directed=True, indices=int(goal), return_predecessors=True)

    _, sec, peak = timed(baseline, repeat=args.repeat)
    emit(
        step="baseline",
        what="scipy dijkstra per destination",
        goals=int(goals.size),
        seconds=sec,
        peak_traced_mb=peak / 2**20,
        ratio_basic=results["basic"] / sec,
        ratio_full=results["full"] / sec if "full" in results else None,
    )


if __name__ == "__main__":
    main()
