"""The paper's 7-D joint-space roadmap (002, Sec. 4.2: M = 210,000, k = 15, m = 21) and the projection of a demonstration.

Rows:

* ``build``: end-to-end :func:`hioc.roadmap.sample_roadmap` (best and median of ``repeats``), with
  the process's peak resident memory;
* ``phases``: the same build split into the k-NN query (scipy cKDTree, all cores), the CSR build
  (symmetrise, no parallel edges), the validating ``Graph`` constructor and the start-goal
  connectivity check, on the nodes of the first build; sampling (Algorithm 1's Gaussians with
  rejection) is the rest of the best build;
* ``csr_baseline``: the straightforward CSR build measured in the same run, on the same k-NN lists:
  deduplicate both directions with ``np.unique`` and call ``Graph.from_edges`` (lexsort), and the
  ratio to ours (both must give the same graph);
* ``networkx_baseline``: a networkx ``Graph`` of the same k-NN pairs on a subsample, converted with
  ``Graph.from_networkx``, against our CSR build of that subsample;
* ``approximate_knn``: the k-NN query with scipy's approximate search (``eps`` of every value in
  ``knn_eps``), timed after the exact query of ``phases`` on the same nodes: its CPU seconds
  against the exact query's, the share of the exact neighbour pairs it keeps, the largest ratio
  of a returned j-th distance to the exact j-th (at most ``1 + eps``) and the mean edge length
  against the exact one;
* ``projection``: projecting a 100-point demonstration onto the full graph (Eq. 3).

Wall seconds depend on what else runs on the machine (the 1-minute load average is recorded); the
process CPU seconds (all threads) are recorded beside them and change much less. The joint limits
are the Barrett WAM's (libbarrett ``wam7w.conf``), in radians; start and goal are two fixed
configurations inside them.

    hioc bench roadmap                      # M = 210,000, k = 15, best of 3
    hioc bench roadmap --quick              # M = 3,000
"""

from __future__ import annotations

import os
import statistics
from dataclasses import dataclass

import networkx as nx
import numpy as np

from hioc._validation import check_param
from hioc.bench.common import BenchResult, load_average, peak_rss_mb, timed
from hioc.errors import HiocError, InvalidParameterError
from hioc.graph import Graph
from hioc.roadmap import knn_query, project_demonstration, sample_roadmap, symmetric_csr

__all__ = ["GOAL", "START", "WAM_LOWER", "WAM_UPPER", "Config", "run"]

WAM_LOWER = np.array([-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0])
WAM_UPPER = np.array([2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0])
START = np.array([-1.2, 0.5, 0.3, 1.8, -1.0, 0.2, 0.0])
GOAL = np.array([1.2, -0.3, -0.4, 1.2, 0.5, -0.4, 1.0])


@dataclass(frozen=True)
class Config:
    """Size of the roadmap benchmark.

    Attributes
    ----------
    n_nodes : int
        Roadmap nodes M (paper 002: 210,000).
    k : int
        Nearest neighbours (paper 002: 15).
    repeats : int
        Timed builds (best and median reported).
    subsample : int
        Nodes of the networkx baseline.
    knn_eps : str
        Comma-separated ``eps`` of the approximate k-NN rows ("" for none).
    seed : int
    """

    n_nodes: int = 210_000
    k: int = 15
    repeats: int = 3
    subsample: int = 20_000
    knn_eps: str = "0.25,0.5,1"
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """3,000 nodes, one build (about a second)."""
        return cls(n_nodes=3_000, k=10, repeats=1, subsample=1_000)

    def __post_init__(self) -> None:
        owner = "roadmap.Config"
        for name in ("n_nodes", "k", "repeats", "subsample"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")
        self.eps_values  # noqa: B018 (validates)

    @property
    def eps_values(self) -> list[float]:
        """The values of ``knn_eps``."""
        try:
            values = [float(v) for v in self.knn_eps.split(",") if v.strip()]
        except (AttributeError, ValueError):
            values = None
        if values is None or any(not np.isfinite(v) or v <= 0 for v in values):
            raise InvalidParameterError(
                f'roadmap.Config.knn_eps must be comma-separated numbers > 0 (or ""); got '
                f"{self.knn_eps!r}."
            )
        return values


def _baseline_csr(nbr: np.ndarray) -> Graph:
    """The straightforward CSR build: ``np.unique`` over both directions, ``Graph.from_edges``."""
    m = nbr.shape[0]
    tails = np.repeat(np.arange(m, dtype=np.int64), nbr.shape[1])
    hd = nbr.ravel().astype(np.int64)
    keys = np.unique(np.concatenate([tails * m + hd, hd * m + tails]))
    return Graph.from_edges(m, keys // m, keys % m, node_features=np.ones((m, 1)))


def _shared_per_row(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """How many ids every row of ``a`` shares with the same row of ``b`` (ids distinct within a
    row): the repeats in the two rows sorted together."""
    both = np.concatenate([a, b], axis=1)
    both.sort(axis=1)
    return np.sum(both[:, 1:] == both[:, :-1], axis=1)


def _networkx_build(nbr: np.ndarray) -> Graph:
    g = nx.Graph()
    g.add_nodes_from(range(nbr.shape[0]), f=1.0)
    g.add_edges_from((u, int(v)) for u in range(nbr.shape[0]) for v in nbr[u])
    return Graph.from_networkx(g, node_feature_attrs=["f"])


def _our_build(nbr: np.ndarray, dist: np.ndarray) -> Graph:
    indptr, heads, _ = symmetric_csr(nbr, dist)
    return Graph(indptr, heads, node_features=np.ones((nbr.shape[0], 1)))


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Build the roadmap ``repeats`` times, then time its phases, the baselines and a projection."""
    n, k = config.n_nodes, config.k
    result = BenchResult(
        "roadmap",
        f"7-D WAM joint-space roadmap, M = {n}, k = {k}, 21 waypoints; {os.cpu_count()} CPUs.",
        config,
        progress=progress,
    )
    common = {"n_nodes": n, "k": k, "dims": 7, "cpus": os.cpu_count()}

    def build(seed: int, n_nodes: int = n):
        rng = np.random.default_rng(seed)
        return sample_roadmap(START, GOAL, WAM_LOWER, WAM_UPPER, n_nodes=n_nodes, k=k, rng=rng)

    rss0 = peak_rss_mb()
    build(0, n_nodes=min(300, n))  # imports, kernels
    times, cpus, first, peak_first = [], [], None, 0.0
    for r in range(config.repeats):
        t = timed(lambda r=r: build(config.seed + r))
        times.append(t.seconds)
        cpus.append(t.cpu_seconds)
        if r == 0:
            first, peak_first = t.result, peak_rss_mb()
        del t
    result.add(
        "build",
        **common,
        n_edges=first.graph.n_edges,
        seconds_best=min(times),
        seconds_median=statistics.median(times),
        seconds_all=times,
        cpu_seconds_all=cpus,
        peak_rss_mb=peak_rss_mb(),
        peak_rss_first_build_mb=peak_first,
        rss_before_mb=rss0,
        load_avg_1min=load_average(),
    )

    # The same build, phase by phase, on the nodes of the first build.
    points = first.positions
    knn = timed(lambda: knn_query(points, k))
    nbr, dist = knn.result
    csr = timed(lambda: symmetric_csr(nbr, dist))
    indptr, heads, _ = csr.result
    graph = timed(lambda: Graph(indptr, heads, node_features=np.ones((n, 1)), positions=points))
    conn = timed(lambda: graph.result.reachable_from(first.start_node)[first.goal_node])
    measured = knn.seconds + csr.seconds + graph.seconds + conn.seconds
    result.add(
        "phases",
        **common,
        n_edges=graph.result.n_edges,
        sampling_s=max(0.0, min(times) - measured),
        knn_s=knn.seconds,
        csr_build_s=csr.seconds,
        graph_validate_s=graph.seconds,
        connectivity_s=conn.seconds,
        total_s=max(min(times), measured),
        cpu_knn_s=knn.cpu_seconds,
        cpu_csr_build_s=csr.cpu_seconds,
        load_avg_1min=load_average(),
        peak_rss_mb=peak_rss_mb(),
    )

    # The approximate search on the same nodes, after the exact one.
    for eps in config.eps_values:
        approx = timed(lambda eps=eps: knn_query(points, k, eps=eps))
        anbr, adist = approx.result
        kept = _shared_per_row(nbr, anbr)
        result.add(
            "approximate_knn",
            **common,
            eps=eps,
            knn_s=approx.seconds,
            cpu_knn_s=approx.cpu_seconds,
            cpu_ratio_to_exact=approx.cpu_seconds / knn.cpu_seconds,
            exact_pairs_kept=float(kept.sum() / nbr.size),
            max_distance_ratio=float(np.max(adist / np.maximum(dist, 1e-300))),
            mean_length_ratio=float(adist.mean() / dist.mean()),
            load_avg_1min=load_average(),
        )
        del approx, anbr, adist

    # Baseline CSR build on the same k-NN lists.
    base = timed(lambda: _baseline_csr(nbr))
    ours = timed(lambda: _our_build(nbr, dist))
    if not (
        np.array_equal(base.result.heads, ours.result.heads)
        and np.array_equal(base.result.indptr, ours.result.indptr)
    ):
        raise HiocError(
            "the baseline CSR build and symmetric_csr disagree; the benchmark is invalid: report it "
            "with its seed."
        )
    result.add(
        "csr_baseline",
        **common,
        baseline="np.unique + Graph.from_edges",
        baseline_s=base.seconds,
        ours_s=ours.seconds,
        ratio=base.seconds / ours.seconds,
    )
    del base, ours

    # networkx baseline on a subsample.
    s = min(config.subsample, n)
    sub = points[:: max(1, n // s)][:s]
    snbr, sdist = knn_query(sub, min(k, sub.shape[0] - 1))
    nxb = timed(lambda: _networkx_build(snbr))
    ours = timed(lambda: _our_build(snbr, sdist))
    result.add(
        "networkx_baseline",
        **{**common, "n_nodes": sub.shape[0]},
        baseline="networkx.Graph + Graph.from_networkx",
        baseline_s=nxb.seconds,
        ours_s=ours.seconds,
        ratio=nxb.seconds / ours.seconds,
    )

    # Projection of a 100-point demonstration (Eq. 3) onto the full graph.
    tt = np.linspace(0.0, 1.0, 100)[:, None]
    bend = np.array([0.3, 0.5, -0.4, 0.2, 0.1, 0.3, -0.2])
    demo = (1 - tt) * START + tt * GOAL + np.sin(np.pi * tt) * bend
    project_demonstration(first, demo[:5])  # compile / load the numba kernel
    proj = timed(lambda: project_demonstration(first, demo))
    result.add(
        "projection",
        **common,
        demo_points=demo.shape[0],
        path_nodes=int(proj.result.nodes.size),
        seconds=proj.seconds,
        peak_rss_mb=peak_rss_mb(),
    )
    return result
