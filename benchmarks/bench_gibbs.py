"""Benchmark: one Gibbs / IOHC NLL + gradient (paper 000, Eq. 3) at the taxi scale of Table 1.

A random planar road-like graph (a jittered grid with a quarter of its streets removed, restricted to
its largest strongly connected part: ~315,000 states, out-degree ~3), 8 non-negative cost features,
the two road value features of Sec. 5.2, and 10,000 observations from 100 trips of 100 decisions
(each trip to its own destination). Prints JSON lines:

* ``compile``: building the :class:`hioc.gibbs.DecisionSet` (value features evaluated once);
* ``gibbs_nll_first_call`` and ``gibbs_nll``: one ``gibbs_nll(data, w)`` (one Dijkstra per trip
  destination, F* never built), first without and then with the distance limits learnt by the
  previous call (as in every later iteration of a fit, here after a ~5% change of the weights);
* ``soft_backup``: one ``soft_backup_loss(data, w)``;
* ``baseline``: one Dijkstra per action (the naive way to get F*(o, a)), timed on a random
  subsample of actions and extrapolated linearly to all actions, in the same run.

Peak memory is the tracemalloc peak of the timed call (numpy allocations) and the process's maximum
resident set size. Run: ``python benchmarks/bench_gibbs.py`` (``--quick`` for a small smoke run).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
import tracemalloc

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import hioc
from hioc.gibbs import (
    Decision,
    DecisionSet,
    gibbs_nll,
    shortest_path_tree,
    soft_backup_loss,
)
from hioc.planning import cost_to_go
from hioc.value_features import RevisitedIntersection, RevisitedSegment, StackedValueFeatures


def road_like_graph(side: int, rng: np.random.Generator) -> hioc.Graph:
    """Jittered ``side x side`` grid, 25% of the two-way streets removed, largest SCC kept."""
    n = side * side
    pos = np.stack(np.mgrid[0:side, 0:side], axis=-1).reshape(n, 2).astype(float)
    pos += rng.uniform(-0.3, 0.3, pos.shape)
    idx = np.arange(n).reshape(side, side)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    keep = rng.random(a.size) >= 0.25
    a, b = a[keep], b[keep]
    tails, heads = np.concatenate([a, b]), np.concatenate([b, a])
    adj = sp.csr_matrix((np.ones(tails.size), (tails, heads)), shape=(n, n))
    _, labels = connected_components(adj, directed=True, connection="strong")
    big = labels == np.bincount(labels).argmax()
    new_id = np.cumsum(big) - 1
    ok = big[tails] & big[heads]
    tails, heads = new_id[tails[ok]], new_id[heads[ok]]
    pos = pos[big]
    m = int(big.sum())
    length = np.linalg.norm(pos[tails] - pos[heads], axis=1)
    category = rng.integers(0, 4, tails.size)
    feats = np.column_stack(
        [
            length,
            *(length * (category == c) for c in range(4)),
            length * rng.uniform(0.5, 1.5, tails.size),  # "speed"
            rng.integers(1, 4, tails.size).astype(float),  # "lanes"
            np.ones(tails.size),  # per-segment constant (a turn)
        ]
    )
    return hioc.Graph.from_edges(m, tails, heads, feats, positions=pos)


def make_trips(graph, n_trips, steps, rng):
    """Trips of ``steps`` decisions, each a shortest path under noisy costs to its own goal."""
    w_true = np.array([1.0, 0.3, 0.6, 0.9, 1.2, 0.4, 0.2, 0.5])
    trips = []
    while len(trips) < n_trips:
        goal = int(rng.integers(graph.n_nodes))
        noisy = graph.edge_costs(w_true) * rng.uniform(0.7, 1.3, graph.n_edges)
        tree = shortest_path_tree(graph, noisy, goal)
        starts = np.flatnonzero(tree.depth == steps)
        if starts.size == 0:
            continue
        path = tree.path(int(rng.choice(starts)))
        decisions = []
        for t in range(steps):
            u = int(path[t])
            lo, hi = int(graph.indptr[u]), int(graph.indptr[u + 1])
            taken = int(graph.edge_ids([u], [path[t + 1]])[0])
            decisions.append(
                Decision(graph, goal, u, tuple(range(lo, hi)), taken - lo, path[: t + 1])
            )
        trips.append(decisions)
    return trips


def timed(fn):
    """Run ``fn`` twice: timed without tracing, then under tracemalloc for the peak (MiB)."""
    t0 = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - t0
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, seconds, peak / 2**20


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small graph, few trips")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--baseline-sample", type=int, default=20)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    side, n_trips, steps = (80, 10, 30) if args.quick else (570, 100, 100)
    t0 = time.perf_counter()
    graph = road_like_graph(side, rng)
    trips = make_trips(graph, n_trips, steps, rng)
    setup = time.perf_counter() - t0
    vf = StackedValueFeatures(RevisitedSegment(), RevisitedIntersection())
    data, t_compile, mem_compile = timed(lambda: DecisionSet(trips, vf))
    size = {
        "n_nodes": graph.n_nodes,
        "n_edges": graph.n_edges,
        "mean_out_degree": graph.n_edges / graph.n_nodes,
        "n_observations": data.n_decisions,
        "n_actions": data.n_actions_total,
        "n_goals": n_trips,
        "n_cost_features": graph.n_features,
        "n_value_features": data.n_value_features,
    }

    def emit(record):
        print(json.dumps({**record, **size}), flush=True)

    emit({"bench": "setup", "seconds": setup})
    emit({"bench": "compile", "seconds": t_compile, "peak_mb": mem_compile})
    w = np.concatenate([[0.5, -0.5], np.ones(graph.n_features)])
    # First call: no Dijkstra distance limits learnt yet (a fit's first iteration).
    t0 = time.perf_counter()
    gibbs_nll(data, w)
    emit({"bench": "gibbs_nll_first_call", "seconds": time.perf_counter() - t0})
    # Later calls (every further iteration of a fit), weights moved by ~5% as an EG step would.
    w = w * np.exp(0.05 * rng.standard_normal(w.size))
    (loss, _grad), t_nll, mem_nll = timed(lambda: gibbs_nll(data, w))
    emit({"bench": "gibbs_nll", "seconds": t_nll, "peak_mb": mem_nll, "loss": loss})
    _, t_sb, mem_sb = timed(lambda: soft_backup_loss(data, w))
    emit({"bench": "soft_backup", "seconds": t_sb, "peak_mb": mem_sb})

    # Baseline: one shortest-path tree per action (the naive way to get J(T(o, a)) and F*(o, a)),
    # on a random sample of actions, extrapolated linearly to all actions.
    costs = graph.edge_costs(w[2:])
    sample = rng.choice(data.n_actions_total, size=args.baseline_sample, replace=False)
    t0 = time.perf_counter()
    for a in sample:
        dec = data.decisions[int(data.action_decision[a])]
        shortest_path_tree(graph, costs, dec.goal).values[data.ends[a]]
    per_action = (time.perf_counter() - t0) / sample.size
    # The engine's hioc.planning.cost_to_go builds the same tree; one call, for the record.
    t0 = time.perf_counter()
    cost_to_go(graph, costs, int(data.decisions[0].goal))
    emit({"bench": "engine_cost_to_go", "seconds": time.perf_counter() - t0})
    baseline = per_action * data.n_actions_total
    emit(
        {
            "bench": "baseline",
            "method": f"one shortest-path tree per action, {sample.size} sampled actions x "
            f"{data.n_actions_total} actions",
            "seconds_per_dijkstra": per_action,
            "seconds_extrapolated": baseline,
            "speedup_of_gibbs_nll": baseline / t_nll,
        }
    )
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    emit({"bench": "process", "max_rss_mb": rss, "python": sys.version.split()[0]})


if __name__ == "__main__":
    main()
