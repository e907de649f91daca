"""Benchmark: the paper's 7-D joint-space roadmap (002, Sec. 4.2: M = 210,000, k = 15, m = 21).

Prints one JSON object per line:

* ``build``: end-to-end :func:`hioc.roadmap.sample_roadmap` (best and median of ``--repeats``), with
  the process's peak resident memory;
* ``phases``: the same build split into sampling (Algorithm 1's Gaussians with rejection), the
  k-NN query (scipy cKDTree, all cores), the CSR build (symmetrise, no parallel edges), the
  validating ``Graph`` constructor and the start-goal connectivity check;
* ``csr_baseline``: the straightforward CSR build measured in the same run, on the same k-NN lists:
  deduplicate both directions with ``np.unique`` and call ``Graph.from_edges`` (lexsort), and the
  ratio to ours;
* ``networkx_baseline``: a networkx ``Graph`` of the same k-NN pairs on a subsample, converted with
  ``Graph.from_networkx``, against our CSR build of that subsample;
* ``projection``: projecting a 100-point demonstration onto the full graph (Eq. 3).

Wall seconds depend on what else runs on the machine (the 1-minute load average is printed); the
process CPU seconds (all threads) are printed beside them and change much less.

The joint limits are the Barrett WAM's (libbarrett ``wam7w.conf``), in radians; start and goal are
two fixed configurations inside them. Run ``python benchmarks/bench_roadmap.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import time

import networkx as nx
import numpy as np

from hioc import Graph
from hioc.roadmap import (
    _check_connected,
    _sample_nodes,
    default_sigma,
    knn_query,
    project_demonstration,
    sample_roadmap,
    symmetric_csr,
)

WAM_LOWER = np.array([-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0])
WAM_UPPER = np.array([2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0])
START = np.array([-1.2, 0.5, 0.3, 1.8, -1.0, 0.2, 0.0])
GOAL = np.array([1.2, -0.3, -0.4, 1.2, 0.5, -0.4, 1.0])


def peak_mb() -> float:
    """Peak resident memory of this process so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


CPU_SECONDS: list[float] = []  # process CPU time (all threads) of the last timed() call


def timed(fn, *args, **kwargs):
    """Run ``fn``; return its output and wall seconds (CPU seconds go to ``CPU_SECONDS``)."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn(*args, **kwargs)
    wall = time.perf_counter() - t0
    CPU_SECONDS.append(time.process_time() - c0)
    return out, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-nodes", type=int, default=210_000)
    parser.add_argument("--k", type=int, default=15)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--subsample", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    n, k = args.n_nodes, args.k
    common = {"n_nodes": n, "k": k, "dims": 7, "cpus": os.cpu_count()}

    rss0 = peak_mb()
    sample_roadmap(
        START, GOAL, WAM_LOWER, WAM_UPPER, n_nodes=300, k=k, rng=np.random.default_rng(0)
    )
    times, cpus = [], []
    rm = None
    for r in range(args.repeats):
        del rm  # so that peak memory counts one roadmap at a time
        rm, dt = timed(
            sample_roadmap,
            START,
            GOAL,
            WAM_LOWER,
            WAM_UPPER,
            n_nodes=n,
            k=k,
            rng=np.random.default_rng(args.seed + r),
        )
        times.append(dt)
        cpus.append(CPU_SECONDS[-1])
        if r == 0:
            peak_first = peak_mb()
    emit(
        {
            "bench": "build",
            **common,
            "n_edges": rm.graph.n_edges,
            "seconds_best": min(times),
            "seconds_median": statistics.median(times),
            "seconds_all": times,
            "cpu_seconds_all": cpus,
            "peak_rss_mb": peak_mb(),
            "peak_rss_first_build_mb": peak_first,
            "rss_before_mb": rss0,
            "load_avg_1min": os.getloadavg()[0],
        }
    )

    # The same build, phase by phase.
    rng = np.random.default_rng(args.seed)
    sampled, t_sample = timed(
        _sample_nodes, START, GOAL, WAM_LOWER, WAM_UPPER, n, 21, default_sigma(21), rng
    )
    points = sampled[0]
    c_sample = CPU_SECONDS[-1]
    (nbr, dist), t_knn = timed(knn_query, points, k)
    c_knn = CPU_SECONDS[-1]
    (indptr, heads, _lengths), t_csr = timed(symmetric_csr, nbr, dist)
    c_csr = CPU_SECONDS[-1]
    graph, t_graph = timed(Graph, indptr, heads, node_features=np.ones((n, 1)), positions=points)
    _, t_conn = timed(_check_connected, graph, 0, n - 1, k, n)
    emit(
        {
            "bench": "phases",
            **common,
            "n_edges": graph.n_edges,
            "sampling_s": t_sample,
            "knn_s": t_knn,
            "csr_build_s": t_csr,
            "graph_validate_s": t_graph,
            "connectivity_s": t_conn,
            "total_s": t_sample + t_knn + t_csr + t_graph + t_conn,
            "cpu_sampling_s": c_sample,
            "cpu_knn_s": c_knn,
            "cpu_csr_build_s": c_csr,
            "load_avg_1min": os.getloadavg()[0],
            "peak_rss_mb": peak_mb(),
        }
    )

    # Baseline CSR build on the same k-NN lists: np.unique over both directions + from_edges.
    def baseline_csr(nbr: np.ndarray) -> Graph:
        m = nbr.shape[0]
        tails = np.repeat(np.arange(m, dtype=np.int64), nbr.shape[1])
        hd = nbr.ravel().astype(np.int64)
        keys = np.unique(np.concatenate([tails * m + hd, hd * m + tails]))
        return Graph.from_edges(m, keys // m, keys % m, node_features=np.ones((m, 1)))

    base, t_base = timed(baseline_csr, nbr)
    (_, _, _), t_ours = timed(symmetric_csr, nbr, dist)
    _, t_ours_graph = timed(Graph, indptr, heads, node_features=np.ones((n, 1)))
    if not (np.array_equal(base.heads, heads) and np.array_equal(base.indptr, indptr)):
        raise RuntimeError("the baseline and our CSR build disagree")
    emit(
        {
            "bench": "csr_baseline",
            **common,
            "baseline": "np.unique + Graph.from_edges",
            "baseline_s": t_base,
            "ours_s": t_ours + t_ours_graph,
            "ratio": t_base / (t_ours + t_ours_graph),
        }
    )

    # networkx baseline on a subsample.
    s = args.subsample
    sub = points[:: max(1, n // s)][:s]
    (snbr, sdist), _ = timed(knn_query, sub, k)

    def networkx_build(snbr: np.ndarray) -> Graph:
        g = nx.Graph()
        g.add_nodes_from(range(snbr.shape[0]), f=1.0)
        g.add_edges_from((u, int(v)) for u in range(snbr.shape[0]) for v in snbr[u])
        return Graph.from_networkx(g, node_feature_attrs=["f"])

    _, t_nx = timed(networkx_build, snbr)

    def ours_build(snbr: np.ndarray, sdist: np.ndarray) -> Graph:
        ip, hd, _ = symmetric_csr(snbr, sdist)
        return Graph(ip, hd, node_features=np.ones((snbr.shape[0], 1)))

    _, t_sub = timed(ours_build, snbr, sdist)
    emit(
        {
            "bench": "networkx_baseline",
            **common,
            "n_nodes": sub.shape[0],
            "baseline": "networkx.Graph + Graph.from_networkx",
            "baseline_s": t_nx,
            "ours_s": t_sub,
            "ratio": t_nx / t_sub,
        }
    )

    # Projection of a 100-point demonstration (Eq. 3) onto the full graph.
    tt = np.linspace(0.0, 1.0, 100)[:, None]
    bend = np.array([0.3, 0.5, -0.4, 0.2, 0.1, 0.3, -0.2])
    demo = (1 - tt) * START + tt * GOAL + np.sin(np.pi * tt) * bend
    project_demonstration(rm, demo[:5])  # compile / load the numba kernel
    proj, t_proj = timed(project_demonstration, rm, demo)
    emit(
        {
            "bench": "projection",
            **common,
            "demo_points": demo.shape[0],
            "path_nodes": int(proj.nodes.size),
            "seconds": t_proj,
            "peak_rss_mb": peak_mb(),
        }
    )


if __name__ == "__main__":
    main()
