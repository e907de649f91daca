"""The hop-order layout: a renumbering of exactly the graph's edges, built once per graph and goal;
every solver path on it (y = Z, the path-cost potential) gives the Dijkstra start's values; the
finite horizon in linear form gives the log-space recursion's."""

from __future__ import annotations

import dataclasses
import itertools
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import shortest_path

import hioc
from hioc.planning import expected_edge_visits, soft_cost_to_go
from hioc.planning import kernels as K
from hioc.planning.layout import GoalLayout, forget_layouts, goal_layout
from hioc.planning.linear import OrderedSystem, iterate
from hioc.planning.soft import dijkstra_start


def _random_graph(n: int, p: float, seed: int) -> hioc.Graph:
    rng = np.random.default_rng(seed)
    mask = rng.random((n, n)) < p
    np.fill_diagonal(mask, False)
    tails, heads = np.nonzero(mask)
    return hioc.Graph.from_edges(n, tails, heads, rng.uniform(0.5, 1.5, (tails.size, 2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_layout_is_a_hop_order_renumbering_of_the_edges_that_reach_the_goal(seed):
    graph = _random_graph(40, 0.06, seed)
    goal = 3
    layout = GoalLayout(graph, goal)
    order = layout.order
    reach = graph.reaching(goal)
    assert order[0] == goal and sorted(order) == list(np.flatnonzero(reach))
    hops = shortest_path(graph.reverse_adjacency(), indices=goal, unweighted=True)
    assert np.all(np.diff(hops[order]) >= 0)  # by hop distance to the goal
    # The sweeps' patience: the largest hop distance, on the layout and on J's order alike.
    assert layout.hop_depth == int(hops[order].max())
    c = np.random.default_rng(seed).uniform(1.0, 2.0, graph.n_edges)
    ordered = OrderedSystem.build(graph, c, hioc.cost_to_go(graph, c, goal))
    assert ordered.hop_depth == layout.hop_depth
    rank = np.full(graph.n_nodes, -1)
    rank[order] = np.arange(order.size)
    rows = np.repeat(np.arange(order.size), np.diff(layout.indptr))
    # every kept entry is an edge (order[row] -> order[head]); together exactly the edges between
    # nodes that reach the goal, the goal's own out-edges excluded
    np.testing.assert_array_equal(graph.tails[layout.edges], order[rows])
    np.testing.assert_array_equal(graph.heads[layout.edges], order[layout.heads])
    wanted = np.flatnonzero(reach[graph.tails] & reach[graph.heads] & (graph.tails != goal))
    np.testing.assert_array_equal(np.sort(layout.edges), wanted)
    # every node but the goal has an out-edge to a node ranked before it (its discoverer)
    first = np.minimum.reduceat(layout.heads, layout.indptr[1:-1]) if order.size > 1 else []
    assert np.all(np.asarray(first) < np.arange(1, order.size))
    t_indptr, t_tails, t_perm = layout.transpose
    np.testing.assert_array_equal(
        np.diff(t_indptr), np.bincount(layout.heads, minlength=order.size)
    )
    np.testing.assert_array_equal(rows[t_perm], t_tails)
    assert np.all(np.diff(layout.heads[t_perm]) >= 0)


def _bfs_reference(graph: hioc.Graph, goal: int) -> list[int]:
    """Breadth-first discovery order from ``goal`` over the in-edges, in plain Python."""
    rev_indptr, _, rev_tails = graph.reverse
    order, seen, queue = [goal], {goal}, deque([goal])
    while queue:
        v = queue.popleft()
        for u in rev_tails[rev_indptr[v] : rev_indptr[v + 1]].tolist():
            if u not in seen:
                seen.add(u)
                order.append(u)
                queue.append(u)
    return order


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 60),
    p=st.sampled_from([0.02, 0.06, 0.2, 0.5]),
    seed=st.integers(0, 2**32 - 1),
    goal_frac=st.floats(0.0, 0.999),
)
def test_layout_is_the_breadth_first_discovery_order_and_keeps_every_edge_into_it(
    n, p, seed, goal_frac
):
    """Sparse graphs (part of the nodes reach the goal) and dense ones (all do: the layout then
    takes its row lengths from the out-degrees): the order is the discovery order of a plain
    breadth-first search, and row i holds node order[i]'s edges to reaching nodes, in edge order."""
    graph = _random_graph(n, p, seed)
    goal = int(goal_frac * n)
    layout = GoalLayout(graph, goal)
    order = _bfs_reference(graph, goal)
    np.testing.assert_array_equal(layout.order, order)
    rank = np.full(n, -1)
    rank[order] = np.arange(len(order))
    edges = [
        e
        for s in order[1:]
        for e in range(graph.indptr[s], graph.indptr[s + 1])
        if rank[graph.heads[e]] >= 0
    ]
    np.testing.assert_array_equal(layout.edges, edges)
    np.testing.assert_array_equal(layout.heads, rank[graph.heads[edges]])
    sizes = [0] + [int(np.sum(rank[graph.heads[graph.indptr[s] : graph.indptr[s + 1]]] >= 0))
                   for s in order[1:]]  # fmt: skip
    np.testing.assert_array_equal(np.diff(layout.indptr), sizes)


def test_layout_is_cached_per_graph_and_goal_and_dropped_with_it():
    graph = _random_graph(30, 0.1, 4)
    a = goal_layout(graph, 2)
    assert goal_layout(graph, 2) is a and goal_layout(graph, 5) is not a
    soft = soft_cost_to_go(graph, graph.edge_costs([1.0, 1.0]), 2)
    assert soft.system.layout is a and soft.hard is None  # no Dijkstra
    forget_layouts(graph)
    assert goal_layout(graph, 2) is not a


@pytest.mark.parametrize("scale", [1.0, 60.0, 3000.0])
def test_every_solver_path_gives_the_dijkstra_start_values(scale):
    """Scale 1: values below 600 nats, solved for y = Z; 60 and 3000: values up to ~1e3 and ~6e4
    nats, solved with the path-cost potential. All agree with the Dijkstra start (the solver before
    the layouts, in the order of J) and so do their visits."""
    rng = np.random.default_rng(0)
    graph = hioc.Graph.from_grid((25, 25), rng.uniform(1, 3, (25, 25, 1)), connectivity=8)
    costs = graph.edge_costs([scale * 2.0])
    goal = 312
    soft = soft_cost_to_go(graph, costs, goal, tol=1e-11)
    ref = dijkstra_start(graph, costs, goal, 1e-11, 10_000)
    finite = np.isfinite(ref.values)
    np.testing.assert_array_equal(np.isfinite(soft.values), finite)
    np.testing.assert_allclose(soft.values[finite], ref.values[finite], rtol=1e-12, atol=1e-9)
    assert soft.hard is None
    np.testing.assert_allclose(
        expected_edge_visits(graph, costs, 0, goal, values=soft),
        expected_edge_visits(graph, costs, 0, goal, values=ref),
        atol=1e-9,
    )


def test_finite_horizon_linear_form_equals_the_log_space_steps():
    """Z_h = W Z_{h-1} (multiply-adds) against the log-space recursion, values and visits, on a grid
    where far nodes first become reachable at h ~ 20; a cost above 600 nats keeps the log space."""
    rng = np.random.default_rng(1)
    graph = hioc.Graph.from_grid((12, 12), rng.uniform(1, 6, (12, 12, 1)), connectivity=4)
    goal, horizon = 0, 30
    for scale, linear in [(1.0, True), (150.0, False)]:
        costs = graph.edge_costs([scale])
        soft = soft_cost_to_go(graph, costs, goal, horizon=horizon)
        assert (soft.linear_weights is not None) == linear
        by_h = np.empty((horizon + 1, graph.n_nodes))
        by_h[0] = np.inf
        by_h[0, goal] = 0.0
        K.soft_sweeps_jacobi.serial(graph.indptr, graph.heads, costs, goal, by_h, 1, horizon + 1)
        finite = np.isfinite(by_h)
        np.testing.assert_array_equal(np.isfinite(soft.by_horizon), finite)
        np.testing.assert_allclose(soft.by_horizon[finite], by_h[finite], rtol=1e-13, atol=1e-12)
        assert (soft.linear_z is not None) == linear
        if linear:
            np.testing.assert_allclose(soft.linear_z, np.exp(-soft.by_horizon), rtol=1e-13)
        log_space = dataclasses.replace(soft, by_horizon=by_h, linear_weights=None)
        start = np.full(graph.n_nodes, 1.0)
        np.testing.assert_allclose(
            expected_edge_visits(graph, costs, start, goal, values=soft),
            expected_edge_visits(graph, costs, start, goal, values=log_space),
            rtol=1e-11,
            atol=1e-300,
        )


def _log_space_steps(graph, costs, goal, horizon):
    by_h = np.empty((horizon + 1, graph.n_nodes))
    by_h[0] = np.inf
    by_h[0, goal] = 0.0
    K.soft_sweeps_jacobi.serial(graph.indptr, graph.heads, costs, goal, by_h, 1, horizon + 1)
    return by_h


@settings(max_examples=40, deadline=None)
@given(
    side=st.integers(2, 9),
    extra=st.sampled_from([0.0, 0.05, 0.3]),
    horizon=st.integers(1, 40),
    seed=st.integers(0, 2**32 - 1),
)
def test_every_finite_horizon_forward_pass_gives_the_log_space_visits(side, extra, horizon, seed):
    """Grids (near-constant degree: padded rows), with random extra edges (uneven degree: CSR);
    horizons below and above the padded rows' minimum: the linear form's values equal the
    log-space recursion, and its three forward passes (on the kept Z rows, with an exp per node and
    step, in log space) give the same visits."""
    rng = np.random.default_rng(seed)
    n = side * side
    grid = hioc.Graph.from_grid((side, side), np.ones((side, side, 1)), connectivity=4)
    mask = rng.random((n, n)) < extra
    mask[grid.tails, grid.heads] = True
    np.fill_diagonal(mask, False)
    tails, heads = np.nonzero(mask)
    graph = hioc.Graph.from_edges(n, tails, heads, rng.uniform(1.0, 4.0, (tails.size, 1)))
    costs = graph.edge_costs([1.0])
    goal = int(rng.integers(n))
    start = rng.uniform(0.0, 1.0, n) * (rng.random(n) < 0.5)
    start[int(rng.integers(n))] += 1.0
    soft = soft_cost_to_go(graph, costs, goal, horizon=horizon)
    by_h = _log_space_steps(graph, costs, goal, horizon)
    finite = np.isfinite(by_h)
    np.testing.assert_array_equal(np.isfinite(soft.by_horizon), finite)
    np.testing.assert_allclose(soft.by_horizon[finite], by_h[finite], rtol=1e-13, atol=1e-12)
    start[~finite[horizon]] = 0.0  # mass only where the goal is reachable within the horizon
    start[goal] = 0.0
    start[int(graph.tails[np.flatnonzero(graph.heads == goal)[0]])] += 1.0  # a goal's neighbour
    variants = [soft, dataclasses.replace(soft, linear_z=None),
                dataclasses.replace(soft, by_horizon=by_h, linear_weights=None, linear_z=None)]  # fmt: skip
    visits = [expected_edge_visits(graph, costs, start, goal, values=v) for v in variants]
    for other in visits[1:]:
        np.testing.assert_allclose(visits[0], other, rtol=1e-11, atol=1e-300)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_threaded_layout_fill_gives_the_serial_layout(monkeypatch, seed):
    import numba

    graph = _random_graph(300, 0.05, seed)
    serial = GoalLayout(graph, 7)
    monkeypatch.setattr(K, "PARALLEL_MIN_SIZE", 0)
    monkeypatch.setattr(K, "usable_threads", lambda: max(2, numba.get_num_threads()))
    threaded = GoalLayout(graph, 7)
    for name in ("order", "indptr", "heads", "edges"):
        np.testing.assert_array_equal(getattr(threaded, name), getattr(serial, name))


@pytest.mark.parametrize("patience", [0, 400])
def test_a_wave_of_large_changes_is_not_called_hopeless_before_the_hop_depth(patience):
    # 330 sweeps of changes near 0.8 falling at a rate of 0.9995 (hopeless for 10,000 sweeps by
    # extrapolation), then converged: only past the patience may the stall handler hear "hopeless".
    asked = []
    count = itertools.count(1)

    def sweep(_omega):
        k = next(count)
        return 0.8 * 0.9995**k if k < 330 else 0.0

    def stall(sweep_no, _rate, hopeless):
        asked.append((sweep_no, hopeless))
        return hopeless

    run = iterate(sweep, 1e-8, 10_000, relax=False, stall=stall, patience=lambda: patience)
    if patience == 0:
        assert run.status == "stopped" and asked[-1] == (160, True)
    else:
        assert run.status == "converged" and len(run.deltas) == 330
        assert not any(h for _, h in asked)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 3000), st.integers(1, 5), st.integers(1, 400))
def test_chunks_on_threads_covers_every_item_once_in_contiguous_chunks(n, threads, min_chunk):
    import threading

    kernels = K
    seen, lock = [], threading.Lock()

    def kernel(lo, hi, out):
        out[lo:hi] += 1
        with lock:
            seen.append((lo, hi, threading.get_ident()))

    out = np.zeros(n, dtype=np.int64)
    real = kernels.usable_threads
    kernels.usable_threads = lambda: threads
    try:
        kernels.chunks_on_threads(kernel, n, out, min_chunk=min_chunk)
    finally:
        kernels.usable_threads = real
    assert np.all(out == 1)
    chunks = sorted(c[:2] for c in seen)
    assert chunks[0][0] == 0 and chunks[-1][1] == n
    assert all(a[1] == b[0] for a, b in itertools.pairwise(chunks))
    assert len(chunks) == max(1, min(threads, n // min_chunk))
