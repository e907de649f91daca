"""Speed of the inference engine on a paper-sized joint-space graph, against plain numpy.

The graph is paper 002's (Algorithm 1): Gaussians around 21 straight-line waypoints in a 7-D joint
space, M nodes, k nearest neighbours, symmetrised (M = 210,000 and k = 15 give about 4.3M directed
edges), with node costs drawn uniformly from [cost_low, cost_high]. Every timing is the best of
``repeats`` runs and is printed beside a straightforward numpy implementation measured in the same
run, and the soft sweep beside the memory-bandwidth bound (bytes it must read / copy bandwidth
measured in the same run).
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numba
import numpy as np

from hioc.bench import planning_grids
from hioc.data import Demonstration
from hioc.errors import DivergenceError
from hioc.estimators.maxent import group_demonstrations, grouped_objective, maxent_objective
from hioc.graph import Graph
from hioc.planning import cost_to_go, expected_edge_visits, soft_cost_to_go
from hioc.planning import kernels as K
from hioc.planning.layout import GoalLayout, forget_layouts, layout_pass
from hioc.planning.linear import OrderedSystem
from hioc.planning.soft import dijkstra_start
from hioc.roadmap import sample_roadmap
from hioc.runs.protocol import RunResult, markdown_table, to_jsonable

# WAM-like joint limits (radians), used only to shape the sampled graph.
_LOWER = np.array([-2.6, -2.0, -2.8, -0.9, -4.8, -1.6, -2.2])
_UPPER = np.array([2.6, 2.0, 2.8, 3.1, 1.3, 1.6, 2.2])


@dataclass(frozen=True)
class Config:
    """Benchmark sizes and cost range.

    Attributes
    ----------
    n_nodes
        Nodes of the joint-space graph (paper 002: 210,000).
    k
        Nearest neighbours of the graph (symmetrised; 15 gives about 20 edges a node).
    cost_low, cost_high
        Range of the uniform node costs.
    tol
        Tolerance of the infinite-horizon soft values.
    repeats
        Timed repetitions (best of).
    naive
        Also time the straightforward numpy versions.
    grid_side, grid_horizon
        The five-action grid of the finite-horizon run without Dijkstra (1000: 10^6 states).
    load_side, load_horizon
        The grid of the threads-under-load comparison (316: 99,856 states).
    small_sides, small_horizon
        Grid sides (comma-separated) and horizon of the small problems against imitation.
    baseline
        "imitation" (mce_partition_fh + mce_occupancy_measures) or "numpy" (the same dense code).
    seed
        Seed of the graph and its costs.
    """

    n_nodes: int = 210_000
    k: int = 15
    cost_low: float = 2.0
    cost_high: float = 8.0
    tol: float = 1e-8
    repeats: int = 3
    naive: bool = True
    grid_side: int = 1000
    grid_horizon: int = 20
    load_side: int = 316
    load_horizon: int = 100
    small_sides: str = "20,30,40"
    small_horizon: int = 100
    baseline: str = "imitation"
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        return cls(n_nodes=20_000, k=10, repeats=1, grid_side=60, grid_horizon=10, load_side=40,
                   load_horizon=10, small_sides="6", small_horizon=10, baseline="numpy")  # fmt: skip


def best_of(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Best wall time of ``repeats`` calls and the last result."""
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def copy_bandwidth(repeats: int = 5, n_bytes: int = 1 << 28) -> float:
    """Bytes per second moved by ``np.copyto`` (read + write) on arrays larger than the caches."""
    a = np.ones(n_bytes // 8)
    b = np.empty_like(a)
    np.copyto(b, a)
    seconds, _ = best_of(lambda: np.copyto(b, a), repeats)
    return 2 * a.nbytes / seconds


# ------------------------------------------------------------------ straightforward numpy versions
def naive_soft_sweep(graph: Graph, costs: np.ndarray, goal: int, values: np.ndarray) -> np.ndarray:
    """One synchronous (Jacobi) log-space soft Bellman sweep with numpy reductions."""
    x = costs + values[graph.heads]
    starts = graph.indptr[:-1]
    nonempty = graph.out_degree > 0
    m = np.full(graph.n_nodes, np.inf)
    m[nonempty] = np.minimum.reduceat(x, starts[nonempty])
    with np.errstate(invalid="ignore"):
        terms = np.exp(m[graph.tails] - x)
    terms[~np.isfinite(terms)] = 0.0
    s = np.zeros(graph.n_nodes)
    s[nonempty] = np.add.reduceat(terms, starts[nonempty])
    with np.errstate(divide="ignore"):
        new = m - np.log(s)
    new[~np.isfinite(m)] = np.inf
    new[goal] = 0.0
    return new


def naive_soft_values(graph, costs, goal, tol, max_sweeps=2000):
    """Jacobi sweeps from the Dijkstra start until the largest change is below ``tol``."""
    values = cost_to_go(graph, costs, goal).values
    for sweep in range(1, max_sweeps + 1):
        new = naive_soft_sweep(graph, costs, goal, values)
        finite = np.isfinite(new)
        delta = np.max(np.abs(new[finite] - values[finite]))
        values = new
        if delta < tol:
            return values, sweep
    raise DivergenceError("naive soft values did not converge")


def naive_visits(graph, costs, goal, values, start, tol, max_sweeps=5000):
    """Jacobi forward pass ``D = p0 + P^T D`` with ``np.bincount``."""
    x = costs + values[graph.heads]
    with np.errstate(invalid="ignore"):
        pi = np.exp(values[graph.tails] - x)
    pi[~np.isfinite(pi) | (graph.tails == goal)] = 0.0
    p0 = np.zeros(graph.n_nodes)
    p0[start] = 1.0
    occ = p0.copy()
    for sweep in range(1, max_sweeps + 1):
        new = p0 + np.bincount(graph.heads, weights=occ[graph.tails] * pi, minlength=graph.n_nodes)
        delta = np.max(np.abs(new - occ))
        occ = new
        if delta < tol:
            return occ[graph.tails] * pi, sweep
    raise DivergenceError("naive visits did not converge")


def naive_gradient(graph, costs, weights, demo, tol):
    values, _ = naive_soft_values(graph, costs, demo.goal, tol)
    visits, _ = naive_visits(graph, costs, demo.goal, values, demo.start, 1e-10)
    nll = demo.cost(costs) - values[demo.start]
    return nll, demo.feature_counts() - graph.feature_counts(visits)


# ---------------------------------------------------------------------------------------- the run
@dataclass
class Result(RunResult):
    config: Config
    rows: list[dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        return {"benchmark": "planning", "config": asdict(self.config), "rows": self.rows}

    def to_markdown(self) -> str:
        table = [
            [
                r["name"],
                r.get("seconds"),
                r.get("cpu_seconds", ""),
                r.get("baseline", ""),
                r.get("baseline_seconds", ""),
                r.get("note", ""),
            ]
            for r in self.rows
            if "seconds" in r
        ]
        size = next(r for r in self.rows if r["name"] == "problem")
        return "\n".join(
            [
                "# hioc bench planning",
                "",
                f"{size['n_nodes']} nodes, {size['edges']} directed edges, k = {size['k']}; "
                f"peak RSS {size.get('peak_rss_mb', 0):.0f} MB; copy bandwidth "
                f"{size['copy_gb_s']:.1f} GB/s; {size['cpus']} CPUs, numba threads "
                f"{size['threads']}; load average {size['load_start']:.1f} at the start, "
                f"{size.get('load_end', float('nan')):.1f} at the end. Every reference was "
                "measured in the same run.",
                "",
                markdown_table(
                    ["step", "hioc s", "hioc CPU s", "reference", "reference s", "note"], table
                ),
            ]
        )


def _emit(rows: list[dict[str, Any]], row: dict[str, Any], progress: bool) -> None:
    rows.append(row)
    if progress:
        print(json.dumps(row, default=to_jsonable), file=sys.stderr, flush=True)


def _warm_up() -> None:
    """Compile every kernel on a tiny graph so no timing includes numba's compilation."""
    g = Graph.from_grid((6, 6), np.ones((6, 6, 1)) * 3.0, connectivity=8, scale_by_length=False)
    c = g.edge_costs(np.ones(1))
    tree = cost_to_go(g, c, 0)
    K.soft_sweep_serial(g.indptr, g.heads, c, tree.order, 0, tree.values.copy())
    maxent_objective(np.ones(1), [Demonstration(g, tree.path(35))])


def run(config: Config, *, progress: bool = True) -> Result:
    """Build the graph and time every engine step against its numpy counterpart."""
    _warm_up()
    rng = np.random.default_rng(config.seed)
    rows: list[dict[str, Any]] = []
    start_q = _LOWER + 0.2 * (_UPPER - _LOWER)
    goal_q = _LOWER + 0.8 * (_UPPER - _LOWER)
    t0 = time.perf_counter()
    roadmap = sample_roadmap(
        start_q, goal_q, _LOWER, _UPPER, n_nodes=config.n_nodes, k=config.k, rng=rng
    )
    build = time.perf_counter() - t0
    node_costs = rng.uniform(config.cost_low, config.cost_high, roadmap.n_nodes)
    features = np.column_stack([np.ones(roadmap.n_nodes), node_costs - config.cost_low])
    graph = roadmap.graph.with_features(node_features=features)
    weights = np.array([config.cost_low, 1.0])
    costs = graph.edge_costs(weights)
    start, goal = roadmap.start_node, roadmap.goal_node
    bandwidth = copy_bandwidth()
    _emit(rows, {
        "name": "problem", "n_nodes": graph.n_nodes, "cpus": os.cpu_count(),
        "threads": numba.get_num_threads(), "load_start": os.getloadavg()[0], "edges": graph.n_edges, "k": config.k,
        "build_seconds": build, "copy_gb_s": bandwidth / 1e9,
        "cost_range": [config.cost_low, config.cost_high],
    }, progress)  # fmt: skip
    reps = config.repeats

    timed = planning_grids.timed
    t_dij, c_dij, tree = timed(lambda: cost_to_go(graph, costs, goal), reps)
    _emit(rows, {"name": "dijkstra", "seconds": t_dij, "cpu_seconds": c_dij,
                 "note": "compiled, indexed binary heap"}, progress)  # fmt: skip

    t_build, c_build, ordered = timed(lambda: OrderedSystem.build(graph, costs, tree), reps)
    _emit(rows, {"name": "renumber by J + coefficients", "seconds": t_build,
                 "cpu_seconds": c_build, "note": "the Dijkstra start's renumbering (now the "
                 "fallback for values beyond float range)"}, progress)  # fmt: skip
    t_lay, c_lay, layout = timed(lambda: GoalLayout(graph, goal), reps)
    _emit(rows, {"name": "hop-order layout (once per graph and goal)", "seconds": t_lay,
                 "cpu_seconds": c_lay, "note": "breadth-first order from the goal and the CSR "
                 "renumbered by it; no costs involved, cached"}, progress)  # fmt: skip
    exp_c, upper = np.empty(layout.heads.size), np.empty(layout.order.size)
    t_pass, c_pass, _ = timed(
        lambda: layout_pass(layout.indptr, layout.heads, layout.edges, costs, exp_c, upper), reps
    )
    _emit(rows, {"name": "coefficients on the layout (every call)", "seconds": t_pass,
                 "cpu_seconds": c_pass, "note": "exp(-c), row-sum bounds and a path-cost bound "
                 "in one pass"}, progress)  # fmt: skip

    # One sweep of each kind. Bytes an edge must read: head (4) + coefficient or cost (8) + the value
    # it gathers (8); the values written per node are negligible.
    bytes_read = layout.heads.size * (4 + 8 + 8) + layout.indptr.nbytes
    bound = bytes_read / bandwidth
    rhs = np.zeros(layout.order.size)
    rhs[0] = 1.0
    sweep_times = {}
    for name, (ind, cols, coef) in {
        "hop order": (layout.indptr, layout.heads, exp_c),
        "order of J": (ordered.indptr, ordered.heads, ordered.coef),
    }.items():
        y = np.ones(ind.size - 1)
        sweep_times[name] = timed(
            lambda ind=ind, cols=cols, coef=coef, y=y: K.sor_sweep(
                ind, cols, coef, rhs[: y.size], y, 1.0, False, True
            ),
            max(reps, 10),
        )[:2]
    t_lin, c_lin = sweep_times["hop order"]
    values = tree.values.copy()
    t_log, _ = best_of(lambda: K.soft_sweep_serial(graph.indptr, graph.heads, costs, tree.order, goal, values), reps)  # fmt: skip
    naive_sweep = None
    if config.naive:
        naive_sweep, _ = best_of(lambda: naive_soft_sweep(graph, costs, goal, tree.values), reps)
    _emit(rows, {
        "name": "one soft sweep (scaled linear form, hop order)", "seconds": t_lin,
        "cpu_seconds": c_lin, "baseline": "memory-bandwidth bound", "baseline_seconds": bound,
        "bound_seconds": bound, "ratio_to_bound": t_lin / bound, "naive_seconds": naive_sweep,
        "speedup": None if naive_sweep is None else naive_sweep / t_lin,
        "order_of_j_seconds": sweep_times["order of J"][0],
        "order_of_j_cpu_seconds": sweep_times["order of J"][1],
        "note": f"{t_lin / bound:.2f}x the bound (goal: within 2x); in the order of J "
        f"{sweep_times['order of J'][0]:.3g} s"
        + ("" if naive_sweep is None else f"; numpy Jacobi sweep {naive_sweep:.3g} s"),
    }, progress)  # fmt: skip
    _emit(rows, {
        "name": "one soft sweep (log space)", "seconds": t_log, "naive_seconds": naive_sweep,
        "baseline": "" if naive_sweep is None else "numpy Jacobi sweep",
        "baseline_seconds": naive_sweep,
        "speedup": None if naive_sweep is None else naive_sweep / t_log,
        "note": "exp + log per edge; the fallback for huge J - V",
    }, progress)  # fmt: skip

    def first_call():
        forget_layouts(graph)
        return soft_cost_to_go(graph, costs, goal, tol=config.tol)

    t_dstart, c_dstart, dsoft = timed(
        lambda: dijkstra_start(graph, costs, goal, config.tol, 10_000), reps
    )
    t_first, c_first, _ = timed(first_call, reps)
    t_soft, c_soft, soft = timed(lambda: soft_cost_to_go(graph, costs, goal, tol=config.tol), reps)
    _emit(rows, {"name": f"soft values to {config.tol:g}, Dijkstra start in the order of J",
                 "seconds": t_dstart, "cpu_seconds": c_dstart, "sweeps": dsoft.sweeps,
                 "note": f"the solver before the layout (now the fallback); {dsoft.sweeps} "
                 "sweeps"}, progress)  # fmt: skip
    _emit(rows, {"name": f"soft values to {config.tol:g}, first call on the graph and goal",
                 "seconds": t_first, "cpu_seconds": c_first, "baseline": "Dijkstra start",
                 "baseline_seconds": t_dstart, "baseline_cpu_seconds": c_dstart,
                 "note": "builds the hop-order layout"}, progress)  # fmt: skip
    row = {
        "name": f"soft values to {config.tol:g}, repeated call (layout cached)",
        "seconds": t_soft, "cpu_seconds": c_soft, "sweeps": soft.sweeps,
        "error_bound": soft.error_bound, "baseline": "Dijkstra start",
        "baseline_seconds": t_dstart, "baseline_cpu_seconds": c_dstart,
        "max_abs_difference_to_dijkstra_start": float(np.max(np.abs(
            soft.values[np.isfinite(soft.values)] - dsoft.values[np.isfinite(dsoft.values)]))),
        "sweeps_at_bound_seconds": soft.sweeps * bound,
        "note": f"{soft.sweeps} sweeps (goal: 0.3 s); the sweeps alone at the bandwidth bound: "
        f"{soft.sweeps * bound:.3g} s",
    }  # fmt: skip
    if config.naive:
        t_nsoft, (nvals, nsweeps) = best_of(
            lambda: naive_soft_values(graph, costs, goal, config.tol), 1
        )
        finite = np.isfinite(nvals)
        row.update(naive_seconds=t_nsoft, naive_sweeps=nsweeps, speedup=t_nsoft / t_soft,
                   max_abs_difference=float(np.max(np.abs(nvals[finite] - soft.values[finite]))))  # fmt: skip
        row["note"] += f"; {t_nsoft / t_soft:.1f}x faster than numpy Jacobi ({nsweeps} sweeps)"
    _emit(rows, row, progress)

    t_vis, c_vis, visits = timed(
        lambda: expected_edge_visits(graph, costs, start, goal, values=soft), reps
    )
    row = {"name": "expected visits", "seconds": t_vis, "cpu_seconds": c_vis,
           "expected_path_length": float(visits.sum())}  # fmt: skip
    if config.naive:
        t_nvis, (nvis, nsw) = best_of(
            lambda: naive_visits(graph, costs, goal, soft.values, start, 1e-10), 1
        )
        row.update(naive_seconds=t_nvis, naive_sweeps=nsw, speedup=t_nvis / t_vis,
                   baseline="numpy Jacobi passes", baseline_seconds=t_nvis,
                   note=f"{t_nvis / t_vis:.1f}x faster than numpy ({nsw} passes)",
                   max_abs_difference=float(np.max(np.abs(nvis - visits))))  # fmt: skip
    _emit(rows, row, progress)

    demo = Demonstration(graph, tree.path(start))

    def first_gradient():
        forget_layouts(graph)
        return maxent_objective(weights, [demo], tol=config.tol)

    t_gfirst, c_gfirst, _ = timed(first_gradient, reps)
    _emit(rows, {"name": "one MaxEnt gradient, first call on the graph and goal",
                 "seconds": t_gfirst, "cpu_seconds": c_gfirst,
                 "note": "builds the layout and its transpose"}, progress)  # fmt: skip
    t_grad, c_grad, (nll, grad) = timed(
        lambda: maxent_objective(weights, [demo], tol=config.tol), reps
    )
    row = {"name": "one MaxEnt gradient, repeated call (layout cached)", "seconds": t_grad,
           "cpu_seconds": c_grad, "nll": nll,
           "note": "soft values + visits + feature counts (goal: 0.7 s)"}  # fmt: skip
    if config.naive:
        t_ngrad, (nnll, ngrad) = best_of(
            lambda: naive_gradient(graph, costs, weights, demo, config.tol), 1
        )
        row.update(naive_seconds=t_ngrad, speedup=t_ngrad / t_grad,
                   baseline="numpy", baseline_seconds=t_ngrad,
                   max_abs_gradient_difference=float(np.max(np.abs(ngrad - grad))),
                   nll_difference=float(abs(nnll - nll)))  # fmt: skip
        row["note"] += f"; {t_ngrad / t_grad:.1f}x faster than numpy"
    _emit(rows, row, progress)

    # Inside a fit every evaluation after the first is warm-started from the previous soft values
    # (no Dijkstra, the renumbered graph reused): time the next step at weights 5% larger.
    groups = group_demonstrations([demo])
    warm: dict = {}
    grouped_objective(weights, groups, 1, 0.0, None, config.tol, warm)
    first = warm.copy()

    def warm_step():
        warm.clear()
        warm.update(first)
        return grouped_objective(1.05 * weights, groups, 1, 0.0, None, config.tol, warm)

    t_warm, c_warm, (wnll, _) = timed(warm_step, reps)
    cold_nll = maxent_objective(1.05 * weights, [demo], tol=config.tol)[0]
    _emit(rows, {"name": "one MaxEnt gradient, warm-started (inside a fit)", "seconds": t_warm,
                 "cpu_seconds": c_warm, "baseline": "repeated call", "baseline_seconds": t_grad,
                 "nll_difference_to_cold": float(abs(wnll - cold_nll)),
                 "note": "grouped_objective with the previous soft values"}, progress)  # fmt: skip

    # Divergence is detected, not returned as a wrong number: node costs in [0.5, 2] as in DESIGN.md.
    cheap = graph.edge_costs(np.array([0.5, 1.5 / (config.cost_high - config.cost_low)]))
    t0 = time.perf_counter()
    try:
        soft_cost_to_go(graph, cheap, goal, tol=config.tol)
        detected = False
    except DivergenceError:
        detected = True
    _emit(rows, {"name": "divergence detected (node costs 0.5-2)", "seconds": time.perf_counter() - t0,
                 "detected": detected}, progress)  # fmt: skip
    emit = lambda row: _emit(rows, row, progress)  # noqa: E731
    planning_grids.no_dijkstra(emit, config.grid_side, config.grid_horizon, reps)
    planning_grids.threads_under_load(emit, config.load_side, config.load_horizon, reps)
    sides = [int(v) for v in config.small_sides.split(",") if v.strip()]
    planning_grids.small_problems(emit, sides, config.small_horizon, config.baseline, reps)
    rows[0]["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows[0]["load_end"] = os.getloadavg()[0]
    return Result(config, rows)
