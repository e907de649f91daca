"""Soft values where the sweeps stall undecided (issue 9): a 7-D k-NN roadmap with rho near one.

The case that stalled a manipulation fit: an M-node joint-space roadmap (k = 10), node costs
``s U(0.5, 2)`` on every edge's head, with ``s`` chosen (by ARPACK on the symmetric similar matrix)
so that ``rho(exp(-c)) = 1 +- 0.001``: no row-sum certificate holds, the sweeps stall, and the old
fallback factored ``I - C`` by a sparse LU (COLAMD), whose fill on a 7-D graph is nearly dense.

Rows:

* ``plan``: the fill count of :func:`hioc.planning.divergence.direct_plan` (refused or not, and
  how long counting took);
* ``solve``: :func:`hioc.soft_cost_to_go` for each ``rho`` (wall, CPU, peak RSS growth, outcome);
* ``lu_baseline`` (``--baseline-seconds`` > 0): the old fallback, scipy's ``splu`` of ``I - C``
  with its default ordering, in a child process stopped after that many seconds (wall and peak
  RSS of the child; "stopped" where it did not finish).

Commands::

    hioc bench undecided                        # M = 20,000, rho = 1.001 and 0.999
    hioc bench undecided --baseline-seconds 300 # and the old LU, stopped after 5 min
    hioc bench undecided --quick                # M = 1,000
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hioc._validation import check_param
from hioc.bench.common import BenchResult, load_average, timed
from hioc.bench.roadmap import GOAL, START, WAM_LOWER, WAM_UPPER
from hioc.errors import HiocError
from hioc.planning import soft_cost_to_go
from hioc.planning.divergence import direct_plan
from hioc.roadmap import sample_roadmap

__all__ = ["Config", "run"]


@dataclass(frozen=True)
class Config:
    """Size of the undecided-case benchmark.

    Attributes
    ----------
    n_nodes : int
        Roadmap nodes M (the stalled fit: 20,000).
    k : int
        Nearest neighbours.
    rho_offset : float
        The spectral radii measured: ``1 + rho_offset`` and ``1 - rho_offset``.
    baseline_seconds : int
        Wall limit of the old LU fallback in a child process (0: not run).
    seed : int
    """

    n_nodes: int = 20_000
    k: int = 10
    rho_offset: float = 1e-3
    baseline_seconds: int = 0
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """1,000 nodes (a second or two)."""
        return cls(n_nodes=1_000)

    def __post_init__(self) -> None:
        owner = "undecided.Config"
        check_param(owner, "n_nodes", self.n_nodes, int, 100, None, closed="left")
        check_param(owner, "k", self.k, int, 1, None, closed="left")
        check_param(owner, "rho_offset", self.rho_offset, float, 0.0, 0.5)
        check_param(owner, "baseline_seconds", self.baseline_seconds, int, 0, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")


def _rss_mb(pid: int | None = None) -> float:
    with open(f"/proc/{pid or 'self'}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_during(fn, pid_of=lambda: None):
    """``(result, peak RSS in MiB)`` of this process (or ``pid_of()``) sampled every 20 ms."""
    peak, done = [0.0], [False]

    def watch() -> None:
        while not done[0]:
            try:
                peak[0] = max(peak[0], _rss_mb(pid_of()))
            except (OSError, ValueError):
                pass
            time.sleep(0.02)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        return fn(), peak
    finally:
        done[0] = True
        thread.join()


def case(config: Config):
    """The roadmap, node costs and goal of the benchmark, and ``rho`` at scale 1."""
    rng = np.random.default_rng(config.seed)
    roadmap = sample_roadmap(START, GOAL, WAM_LOWER, WAM_UPPER, n_nodes=config.n_nodes,
                             k=config.k, rng=rng, progress=False)  # fmt: skip
    graph, goal = roadmap.graph, roadmap.goal_node
    node = rng.uniform(0.5, 2.0, graph.n_nodes)
    n = graph.n_nodes
    keep = np.arange(n) != goal
    W = sp.csr_matrix((np.ones(graph.n_edges), graph.heads, graph.indptr), shape=(n, n))
    W = W[keep][:, keep]

    def rho(scale: float) -> float:  # W D is similar to the symmetric D^1/2 W D^1/2
        half = sp.diags(np.exp(-0.5 * scale * node[keep]))
        return float(spla.eigsh(half @ W @ half, k=1, which="LA", tol=1e-12,
                                return_eigenvectors=False)[0])  # fmt: skip

    s0, s1 = 2.0, 4.0
    f0, f1 = np.log(rho(s0)), np.log(rho(s1))
    for _ in range(30):  # secant on log rho(s) = 0
        s0, f0, s1 = s1, f1, s1 - f1 * (s1 - s0) / (f1 - f0)
        f1 = np.log(rho(s1))
        if abs(f1) < 1e-13:
            break
    return graph, s1 * node, goal, roadmap.start_node, float(np.exp(f1))


_BASELINE = """
import sys, numpy as np, scipy.sparse as sp, scipy.sparse.linalg as spla
d = np.load(sys.argv[1])
n = int(d["n"])
C = sp.csr_matrix((d["coef"], d["heads"], d["indptr"]), shape=(n, n))
lu = spla.splu((sp.identity(n, format="csr") - C).tocsc())
print(lu.L.nnz + lu.U.nnz)
"""


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Time the decision and solve at both radii, then (optionally) the old LU fallback."""
    graph, node_cost, goal, start, rho1 = case(config)
    n = graph.n_nodes
    result = BenchResult(
        "undecided",
        f"7-D roadmap M = {n}, k = {config.k}, {graph.n_edges} edges; node costs put rho at "
        f"1 +- {config.rho_offset:g}; {os.cpu_count()} CPUs.",
        config,
        progress=progress,
    )
    common = {"n_nodes": n, "n_edges": graph.n_edges, "k": config.k}
    plan = timed(lambda: direct_plan(graph.indptr, graph.heads))
    result.add("plan", **common, refused=plan.result is None, seconds=plan.seconds,
               fill=None if plan.result is None else plan.result.fill)  # fmt: skip
    for rho in (1.0 + config.rho_offset, 1.0 - config.rho_offset):
        costs = node_cost[graph.heads] + np.log(rho1 / rho)  # a shift d scales rho by e^-d

        def solve(costs=costs):
            try:
                soft = soft_cost_to_go(graph, costs, goal)
                return (
                    f"solved: V(start) = {soft.values[start]:.9f}, error <= {soft.error_bound:.1e}"
                )
            except HiocError as exc:
                return f"{type(exc).__name__}: {str(exc)[:160]}"

        base = _rss_mb()
        c0, t0 = time.process_time(), time.perf_counter()
        outcome, peak = _peak_during(solve)
        result.add("solve", **common, rho=rho, seconds=time.perf_counter() - t0,
                   cpu_seconds=time.process_time() - c0, rss_growth_mb=max(0.0, peak[0] - base),
                   outcome=outcome, load_avg_1min=load_average())  # fmt: skip
    if config.baseline_seconds:
        result.add("lu_baseline", **common, **_baseline(graph, node_cost, goal, rho1, config))
    return result


def _baseline(graph, node_cost, goal, rho1, config: Config) -> dict:
    """scipy's splu of ``I - C`` (C = exp(-c), goal row empty) in a child, stopped at the limit."""
    costs = node_cost[graph.heads] + np.log(rho1 / (1.0 + config.rho_offset))
    tails = np.repeat(np.arange(graph.n_nodes), graph.out_degree)
    coef = np.where(tails == goal, 0.0, np.exp(-costs))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "system.npz")
        np.savez(path, n=graph.n_nodes, coef=coef, heads=graph.heads, indptr=graph.indptr)
        child = subprocess.Popen([sys.executable, "-c", _BASELINE, path],
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)  # fmt: skip
        t0 = time.perf_counter()

        def wait() -> str | None:
            try:
                return child.communicate(timeout=config.baseline_seconds)[0].strip()
            except subprocess.TimeoutExpired:
                child.kill()
                child.communicate()
                return None

        nnz, peak = _peak_during(wait, pid_of=lambda: child.pid)
    return {
        "seconds": time.perf_counter() - t0,
        "finished": nnz is not None,
        "factor_nnz": int(nnz) if nnz else None,
        "child_peak_rss_mb": peak[0],
        "limit_s": config.baseline_seconds,
        "load_avg_1min": load_average(),
    }
