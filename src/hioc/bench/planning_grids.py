"""The finite-horizon parts of ``hioc bench planning``: grids, threads under load, small problems.

All on issue 9's five-action grid (:func:`five_action_grid`: stay + 4 moves, a move into a wall
stays, state costs U(2, 8), goal in the centre, one edge per distinct successor with cost
``cost(s) - log m`` for m merged actions):

* **no Dijkstra**: the finite-horizon soft values and visits on a 10^6-state grid beside a Dijkstra
  (:func:`hioc.cost_to_go`) on the same grid, which the finite horizon no longer runs;
* **threads under load**: a finite-horizon solve on a 99,856-state grid, serial, threaded by force
  and as dispatched, on the machine as it is and with a busy-loop process started beside it;
* **small problems**: one MCE IRL step (finite-horizon soft values + occupancy, H = 100) against
  imitation's ``mce_partition_fh`` + ``mce_occupancy_measures`` on the same grid as a dense MDP.
  The two solve different boundary problems (hioc: paths of at most H edges to the goal; imitation:
  H-step trajectories that end anywhere), so only the times are compared.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

import hioc
from hioc.planning import cost_to_go, expected_edge_visits, soft_cost_to_go
from hioc.planning import kernels as K

Emit = Callable[[dict[str, Any]], None]


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    """Best wall and best CPU (process) time of ``repeats`` calls, and the last result."""
    wall, cpu, out = np.inf, np.inf, None
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu, out


def load() -> float:
    """The one-minute load average."""
    return os.getloadavg()[0]


def five_action_grid(side: int, seed: int = 0) -> tuple[hioc.Graph, np.ndarray, int, np.ndarray]:
    """Issue 9's grid: ``(graph, edge costs, centre goal, successors (S, 5))``."""
    rng = np.random.default_rng(seed)
    n = side * side
    cost = rng.uniform(2, 8, n)
    r, c = np.divmod(np.arange(n), side)
    succ = [np.arange(n)]
    for dr, dc in [(-1, 0), (1, 0), (0, -1), (0, 1)]:
        rr, cc = r + dr, c + dc
        ok = (rr >= 0) & (rr < side) & (cc >= 0) & (cc < side)
        succ.append(np.where(ok, rr * side + cc, np.arange(n)))
    successors = np.stack(succ, 1)
    key = np.repeat(np.arange(n), 5) * n + successors.ravel()
    keys, m = np.unique(key, return_counts=True)
    tails, heads = np.divmod(keys, n)
    graph = hioc.Graph.from_edges(n, tails, heads, np.ones((tails.size, 1)))
    return graph, cost[tails] - np.log(m), (side // 2) * side + side // 2, successors


def mce_step(graph: hioc.Graph, costs: np.ndarray, goal: int, horizon: int) -> np.ndarray:
    """One MCE IRL step of hioc: finite-horizon soft values, then the expected edge visits."""
    soft = soft_cost_to_go(graph, costs, goal, horizon=horizon)
    return expected_edge_visits(graph, costs, 0, goal, values=soft)


# ------------------------------------------------------------------------------ the 10^6-state grid
def no_dijkstra(emit: Emit, side: int, horizon: int, repeats: int) -> None:
    graph, costs, goal, _ = five_action_grid(side)
    t_dij, c_dij, _ = timed(lambda: cost_to_go(graph, costs, goal), repeats)
    t_soft, c_soft, soft = timed(
        lambda: soft_cost_to_go(graph, costs, goal, horizon=horizon), repeats
    )
    d = max(0, min(horizon // 3, side // 2 - 1))  # a start 2d <= H moves from the goal
    t_vis, c_vis, _ = timed(
        lambda: expected_edge_visits(graph, costs, goal - d * side - d, goal, values=soft), repeats
    )
    common = {"states": graph.n_nodes, "edges": graph.n_edges, "horizon": horizon, "load": load()}
    emit({**common, "name": f"finite horizon H={horizon}: soft values ({graph.n_nodes:,} states)",
          "seconds": t_soft, "cpu_seconds": c_soft, "baseline_seconds": t_dij,
          "baseline": "a Dijkstra on the same grid (not run by the finite horizon)",
          "dijkstra_in_pass": soft.hard is not None,
          "note": f"{t_soft / t_dij:.1f}x one Dijkstra ({t_dij:.3g} s), which it no longer runs"})  # fmt: skip
    emit({**common, "name": f"finite horizon H={horizon}: expected visits", "seconds": t_vis,
          "cpu_seconds": c_vis, "dijkstra_cpu_seconds": c_dij})  # fmt: skip


# ------------------------------------------------------------------------- threads under load
def _spin(stop) -> None:  # pragma: no cover - runs in the busy-loop process
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


def _forced_threads(graph, costs, goal, horizon):
    """The finite-horizon values with the threaded kernel on every thread numba has, unconditionally."""
    by_h = np.empty((horizon + 1, graph.n_nodes))
    by_h[0] = np.inf
    by_h[0, goal] = 0.0
    for h in range(1, horizon + 1):  # one step a call, as before the change
        K.soft_sweeps_jacobi.parallel(graph.indptr, graph.heads, costs, goal, by_h, h, h + 1)
    return by_h


def _serial(graph, costs, goal, horizon):
    by_h = np.empty((horizon + 1, graph.n_nodes))
    by_h[0] = np.inf
    by_h[0, goal] = 0.0
    K.soft_sweeps_jacobi.serial(graph.indptr, graph.heads, costs, goal, by_h, 1, horizon + 1)
    return by_h


def threads_under_load(emit: Emit, side: int, horizon: int, repeats: int) -> None:
    graph, costs, goal, _ = five_action_grid(side)
    variants = {
        "serial kernel": lambda: _serial(graph, costs, goal, horizon),
        f"threaded kernel, {numba.get_num_threads()} threads forced": lambda: _forced_threads(
            graph, costs, goal, horizon
        ),
        "hioc (threads where cores are idle)": lambda: soft_cost_to_go(
            graph, costs, goal, horizon=horizon
        ),
    }
    for fn in variants.values():
        fn()  # compile
    for busy in (False, True):
        stop = multiprocessing.Event()
        spinner = None
        if busy:
            spinner = multiprocessing.Process(target=_spin, args=(stop,), daemon=True)
            spinner.start()
            time.sleep(0.5)
        try:
            times = {name: timed(fn, repeats)[:2] for name, fn in variants.items()}
        finally:
            if spinner is not None:
                stop.set()
                spinner.join(5)
        serial = times["serial kernel"][0]
        for name, (wall, cpu) in times.items():
            emit({"name": f"threads{' + busy-loop process' if busy else ''}: {name}",
                  "states": graph.n_nodes, "horizon": horizon, "seconds": wall,
                  "cpu_seconds": cpu, "baseline_seconds": serial, "baseline": "serial kernel",
                  "ratio_to_serial": wall / serial, "busy_loop": busy, "load": load(),
                  "note": f"{wall / serial:.2f}x serial"})  # fmt: skip


# ------------------------------------------------------------------------------ small problems
def one_blas_thread():
    """A context in which BLAS runs on one thread (threadpoolctl, where installed).

    The small problems are timed in it: after the dense baseline's calls, OpenBLAS's threads kept
    spinning and slowed hioc's single-threaded step timed next in about one run in four on the
    loaded machine (S = 400: 1.36-1.45 instead of 0.75-0.85 ms, load 17-21); with one BLAS thread
    that did not happen in ten runs, and imitation's own time was the same (62-69 ms)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn / scipy stacks
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def small_problems(emit: Emit, sides: list[int], horizon: int, baseline: str, repeats: int):
    with one_blas_thread():
        _small_problems(emit, sides, horizon, baseline, repeats)


def _small_problems(emit: Emit, sides: list[int], horizon: int, baseline: str, repeats: int):
    from hioc.bench.mdp import mce_baseline

    name, partition, occupancy = mce_baseline(baseline)
    for side in sides:
        graph, costs, goal, succ = five_action_grid(side)
        S = graph.n_nodes
        cost_s = np.random.default_rng(0).uniform(2, 8, S)  # five_action_grid's state costs
        P = np.zeros((S, 5, S))
        P[np.repeat(np.arange(S), 5), np.tile(np.arange(5), S), succ.ravel()] = 1.0
        init = np.zeros(S)
        init[0] = 1.0

        def theirs(P=P, R=-cost_s, init=init):
            env, (_V, _Q, pi) = partition(P, R, horizon, init)
            return occupancy(env, R, pi)

        mce_step(graph, costs, goal, horizon)
        t_ours, c_ours, _ = timed(lambda g=graph, c=costs, q=goal: mce_step(g, c, q, horizon),
                                  max(repeats, 20))  # fmt: skip
        reps_base = repeats if S <= 400 else 1
        t_base, c_base, _ = timed(theirs, reps_base)
        emit({"name": f"small problem S={S:,}, H={horizon}: one MCE IRL step", "states": S,
              "edges": graph.n_edges, "horizon": horizon, "seconds": t_ours, "cpu_seconds": c_ours,
              "baseline_seconds": t_base, "baseline_cpu_seconds": c_base, "baseline": name,
              "speedup": t_base / t_ours, "load": load(),
              "note": f"{t_base / t_ours:.0f}x {name} (CPU: {c_base / c_ours:.0f}x)"})  # fmt: skip
