"""One Gibbs / IOHC NLL + gradient (paper 000, Eq. 3) at the taxi scale of Table 1, against one Dijkstra per action.

A random planar road-like graph (a jittered grid with a quarter of its streets removed, restricted to
its largest strongly connected part: ~315,000 states at ``side = 570``, out-degree ~3), 8
non-negative cost features, the two road value features of Sec. 5.2, and 10,000 observations from
100 trips of 100 decisions (each trip to its own destination). Rows:

* ``setup``: the graph and the trips;
* ``compile``: building the :class:`hioc.DecisionSet` (value features evaluated once);
* ``gibbs_nll_first_call`` and ``gibbs_nll``: one ``gibbs_nll(data, w)`` (one Dijkstra per trip
  destination, F* never built), first without and then with the distance limits learnt by the
  previous call (as in every later iteration of a fit, here after a ~5% change of the weights);
* ``soft_backup``: one ``soft_backup_loss(data, w)``;
* ``engine_cost_to_go``: one :func:`hioc.cost_to_go` (a full shortest-path tree);
* ``baseline``: one shortest-path tree per action (the naive way to get F*(o, a)), timed on a random
  sample of actions and extrapolated linearly to all actions, in the same run.

    hioc bench gibbs                        # the taxi scale (570 x 570 grid)
    hioc bench gibbs --quick                # a 1,600-node smoke run
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

import hioc
from hioc._validation import check_param
from hioc.bench.common import BenchResult, peak_rss_mb, timed
from hioc.estimators.surrogates import soft_backup_loss
from hioc.value_features import RevisitedIntersection, RevisitedSegment, StackedValueFeatures

__all__ = ["Config", "make_trips", "road_like_graph", "run"]

#: Weights of the 8 cost features under which the demonstrated trips are (noisy) shortest paths.
TRUE_WEIGHTS = np.array([1.0, 0.3, 0.6, 0.9, 1.2, 0.4, 0.2, 0.5])


@dataclass(frozen=True)
class Config:
    """Size of the Gibbs benchmark.

    Attributes
    ----------
    side : int
        Junctions per side of the jittered grid (570: about 323,000 states).
    n_trips : int
        Trips, each to its own destination.
    steps : int
        Decisions per trip.
    baseline_sample : int
        Actions whose shortest-path tree the baseline times.
    seed : int
    """

    side: int = 570
    n_trips: int = 100
    steps: int = 100
    baseline_sample: int = 20
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """A 40 x 40 grid, 8 trips of 20 decisions (well under a second)."""
        return cls(side=40, n_trips=8, steps=20, baseline_sample=5)

    def __post_init__(self) -> None:
        owner = "gibbs.Config"
        check_param(owner, "side", self.side, int, 3, None, closed="left")
        for name in ("n_trips", "steps", "baseline_sample"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")


def road_like_graph(side: int, rng: np.random.Generator) -> hioc.Graph:
    """Jittered ``side x side`` grid, 25% of the two-way streets removed, largest SCC kept.

    Its 8 edge features: length, length per road category (4), length times a random "speed",
    a random lane count, and a per-segment constant (a turn).
    """
    n = side * side
    pos = np.stack(np.mgrid[0:side, 0:side], axis=-1).reshape(n, 2).astype(float)
    pos += rng.uniform(-0.3, 0.3, pos.shape)
    idx = np.arange(n).reshape(side, side)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    keep = rng.random(a.size) >= 0.25
    a, b = a[keep], b[keep]
    tails, heads = np.concatenate([a, b]), np.concatenate([b, a])
    grid = hioc.Graph.from_edges(n, tails, heads, np.ones((tails.size, 1)))
    labels = grid.strong_components
    big = labels == np.bincount(labels).argmax()
    new_id = np.cumsum(big) - 1
    ok = big[tails] & big[heads]
    tails, heads = new_id[tails[ok]], new_id[heads[ok]]
    pos = pos[big]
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
    return hioc.Graph.from_edges(int(big.sum()), tails, heads, feats, positions=pos)


def make_trips(
    graph: hioc.Graph, n_trips: int, steps: int, rng: np.random.Generator
) -> list[list[hioc.Decision]]:
    """Trips of ``steps`` decisions, each a shortest path under noisy costs to its own goal."""
    trips = []
    while len(trips) < n_trips:
        goal = int(rng.integers(graph.n_nodes))
        noisy = graph.edge_costs(TRUE_WEIGHTS) * rng.uniform(0.7, 1.3, graph.n_edges)
        tree = hioc.cost_to_go(graph, noisy, goal)
        starts = np.flatnonzero(tree.depth == steps)
        if starts.size == 0:
            continue
        trips.append(hioc.decisions_from_path(graph, tree.path(int(rng.choice(starts)))))
    return trips


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Time one NLL + gradient, the soft backup and the per-action baseline."""
    rng = np.random.default_rng(config.seed)
    setup = timed(lambda: road_like_graph(config.side, rng))
    graph = setup.result
    trips_t = timed(lambda: make_trips(graph, config.n_trips, config.steps, rng))
    trips = trips_t.result
    vf = StackedValueFeatures(RevisitedSegment(), RevisitedIntersection())
    compiled = timed(lambda: hioc.DecisionSet(trips, vf), trace_memory=True)
    data = compiled.result
    size = {
        "n_nodes": graph.n_nodes,
        "n_edges": graph.n_edges,
        "mean_out_degree": graph.n_edges / graph.n_nodes,
        "n_observations": data.n_decisions,
        "n_actions": data.n_actions_total,
        "n_goals": config.n_trips,
        "n_cost_features": graph.n_features,
        "n_value_features": data.n_value_features,
    }
    result = BenchResult(
        "gibbs",
        f"Gibbs / IOHC NLL + gradient: {graph.n_nodes} states, {graph.n_edges} transitions, "
        f"{data.n_decisions} observations of {config.n_trips} trips, {graph.n_features} cost and "
        f"{data.n_value_features} value features.",
        config,
        progress=progress,
    )
    result.add("setup", seconds=setup.seconds + trips_t.seconds, **size)
    result.add("compile", seconds=compiled.seconds, peak_mb=compiled.peak_mb)
    w = np.concatenate([[0.5, -0.5], np.ones(graph.n_features)])
    # First call: no Dijkstra distance limits learnt yet (a fit's first iteration).
    first = timed(lambda: hioc.gibbs_nll(data, w))
    result.add("gibbs_nll_first_call", seconds=first.seconds)
    # Later calls (every further iteration of a fit), weights moved by ~5% as an EG step would.
    w = w * np.exp(0.05 * rng.standard_normal(w.size))
    nll = timed(lambda: hioc.gibbs_nll(data, w), trace_memory=True)
    result.add("gibbs_nll", seconds=nll.seconds, peak_mb=nll.peak_mb, loss=float(nll.result[0]))
    sb = timed(lambda: soft_backup_loss(data, w), trace_memory=True)
    result.add("soft_backup", seconds=sb.seconds, peak_mb=sb.peak_mb)

    # Baseline: one shortest-path tree per action (the naive way to get J(T(o, a)) and F*(o, a)),
    # on a random sample of actions, extrapolated linearly to all actions.
    costs = graph.edge_costs(w[2:])
    n_sample = min(config.baseline_sample, data.n_actions_total)
    sample = rng.choice(data.n_actions_total, size=n_sample, replace=False)
    goals = [int(data.decisions[int(data.action_decision[a])].goal) for a in sample]
    base = timed(lambda: [hioc.cost_to_go(graph, costs, g) for g in goals])
    per_action = base.seconds / n_sample
    engine = timed(lambda: hioc.cost_to_go(graph, costs, goals[0]))
    result.add("engine_cost_to_go", seconds=engine.seconds)
    extrapolated = per_action * data.n_actions_total
    result.add(
        "baseline",
        method=f"one shortest-path tree per action, {n_sample} sampled actions x "
        f"{data.n_actions_total} actions",
        seconds_per_dijkstra=per_action,
        seconds_extrapolated=extrapolated,
        speedup_of_gibbs_nll=extrapolated / nll.seconds,
    )
    result.add("process", max_rss_mb=peak_rss_mb(), python=sys.version.split()[0])
    return result
