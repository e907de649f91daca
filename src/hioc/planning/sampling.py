"""Policies, paths and samples of the MaxEnt path distribution.

``pi(e = (s, t) | s) = exp(V(s) - c_e - V(t))`` is the soft policy; walking it from a start draws exact
samples of ``P(path) = exp(-C(path)) / Z(start)``; the most likely path is the cheapest one; the log-
probability of a path is ``-C(path) + V(start)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc._progress import progress_bar
from hioc._validation import check_memory
from hioc.errors import ConvergenceError, InvalidParameterError, NoPathError
from hioc.graph import Graph
from hioc.planning import kernels as K
from hioc.planning.checks import (
    check_costs,
    check_count,
    check_graph,
    check_horizon,
    check_node,
    check_reachable,
)
from hioc.planning.hard import cost_to_go
from hioc.planning.soft import SoftCostToGo, resolve_soft

__all__ = ["most_likely_path", "path_log_probability", "sample_paths", "soft_policy"]


def soft_policy(
    graph: Graph,
    costs: Any,
    goal: int,
    horizon: int | None = None,
    *,
    remaining: int | None = None,
    values: SoftCostToGo | None = None,
) -> np.ndarray:
    """Probability of every edge given its tail under the MaxEnt path distribution, shape (E,).

    ``pi(e = (s, t) | s) = exp(V(s) - c_e - V(t))``, computed as ``exp(-(c_e + V(t)))`` normalised over
    the out-edges of ``s`` (equal at the fixed point, and exactly stochastic where ``V`` is converged
    only to a tolerance). With a horizon, the policy depends on the steps
    left: ``remaining`` (default: the full horizon) uses ``V_remaining`` and ``V_{remaining - 1}``.
    Rows of the goal and of nodes that cannot reach it are zero; every other row sums to one.
    """
    c, soft = resolve_soft(graph, costs, goal, horizon, values)
    if soft.horizon is None and remaining is not None:
        raise InvalidParameterError(
            f"remaining={remaining!r} needs a finite horizon; the infinite-horizon policy does not "
            "depend on the steps left. Pass horizon=T or leave remaining=None."
        )
    if soft.horizon is None:
        v_head = soft.values
    else:
        if remaining is not None and (
            isinstance(remaining, bool) or not isinstance(remaining, (int, np.integer))
        ):
            raise InvalidParameterError(
                f"remaining must be an int in 1..{soft.horizon} (the steps left); got {remaining!r}."
            )
        h = soft.horizon if remaining is None else int(remaining)
        if not 1 <= h <= soft.horizon:
            raise InvalidParameterError(
                f"remaining must be in 1..{soft.horizon}; got {remaining!r}."
            )
        v_head = soft.by_horizon[h - 1]
    out = np.empty(graph.n_edges)
    K.edge_policy(graph.indptr, graph.heads, c, soft.goal, v_head, out)
    return out


def sample_paths(
    graph: Graph,
    costs: Any,
    start: int,
    goal: int,
    n: int,
    rng: np.random.Generator,
    horizon: int | None = None,
    *,
    values: SoftCostToGo | None = None,
    max_length: int | None = None,
) -> list[np.ndarray]:
    """Draw ``n`` independent paths from the MaxEnt path distribution (exact, by its soft policy).

    Returns a list of node arrays, each from ``start`` to ``goal``. With an infinite horizon a walk
    longer than ``max_length`` (default ``100 * N``) raises :class:`hioc.ConvergenceError`.
    """
    check_graph(graph)
    start = check_node(graph, start, "start")
    n = check_count(n, "n")
    if not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)); got {rng!r}."
        )
    if max_length is not None:
        max_length = check_count(max_length, "max_length")
    # Every path is an array of at least two nodes (about 130 bytes with its object), and the walk
    # keeps 3 words per walker: refuse up front what cannot fit.
    check_memory(
        160.0 * n,
        f"sampling n={n:,} paths",
        "Ask for fewer paths, in batches if need be (each batch with its own rng stream).",
    )
    c, soft = resolve_soft(graph, costs, goal, horizon, values)
    p0 = np.zeros(graph.n_nodes)
    p0[start] = 1.0
    check_reachable(soft.values, soft.goal, soft.horizon, p0)
    limit = soft.horizon if soft.horizon is not None else (max_length or 100 * graph.n_nodes)
    if start == soft.goal:
        return [np.array([start], dtype=np.int64) for _ in range(n)]
    # The walk records, step by step, which walkers moved and where; the paths are assembled once
    # at the end (no Python loop over walkers).
    moved: list[np.ndarray] = []
    reached: list[np.ndarray] = []
    active = np.arange(n)
    nodes = np.full(n, start, dtype=np.int64)
    chosen = np.empty(n, dtype=np.int64)
    with progress_bar(total=n, desc="sampling paths", enabled=n * graph.n_nodes >= 10**8) as bar:
        for step in range(limit):
            v_head = (
                soft.values if soft.horizon is None else soft.by_horizon[soft.horizon - step - 1]
            )
            u = rng.random(active.size)
            K.sample_step(graph.indptr, graph.heads, c, v_head, nodes, u, chosen[: active.size])
            nxt = graph.heads[chosen[: active.size]].astype(np.int64)
            moved.append(active)
            reached.append(nxt)
            keep = nxt != soft.goal
            bar.update(int(active.size - keep.sum()))
            active, nodes = active[keep], nxt[keep]
            if active.size == 0:
                break
        else:
            raise ConvergenceError(
                f"{active.size} sampled walks had not reached the goal after {limit} steps; raise "
                "max_length or the costs, or pass a horizon."
            )
    walker = np.concatenate(moved)
    by_walker = np.argsort(walker, kind="stable")  # stable: each walker's steps stay in time order
    steps = np.concatenate(reached)[by_walker]
    lengths = np.bincount(walker, minlength=n)
    paths = np.split(steps, np.cumsum(lengths)[:-1])
    return [np.concatenate(([start], p)) for p in paths]


def most_likely_path(
    graph: Graph, costs: Any, start: int, goal: int, horizon: int | None = None
) -> np.ndarray:
    """The single most probable path: the cheapest one (of at most ``horizon`` edges if given).

    Under ``P(path) ~ exp(-C(path))`` the mode is the minimum-cost path: Dijkstra for an infinite
    horizon, ``horizon`` min-plus (Bellman-Ford) sweeps otherwise. Returns its nodes.
    """
    c = check_costs(graph, costs)
    goal = check_node(graph, goal, "goal")
    start = check_node(graph, start, "start")
    horizon = check_horizon(horizon)
    if horizon is None:
        return cost_to_go(graph, c, goal).path(start)
    check_memory(
        8.0 * (horizon + 1) * graph.n_nodes,
        f"the most likely path within horizon={horizon} on {graph.n_nodes} nodes (one choice per "
        "node and step)",
        "Pass a shorter horizon, or horizon=None for the shortest path of any length.",
    )
    cur = np.full(graph.n_nodes, np.inf)
    cur[goal] = 0.0
    choices = np.empty((horizon + 1, graph.n_nodes), dtype=np.int64)
    nxt = np.empty_like(cur)
    for h in range(1, horizon + 1):
        K.hard_sweep_jacobi(graph.indptr, graph.heads, c, goal, cur, nxt, choices[h])
        cur, nxt = nxt, cur
    if not np.isfinite(cur[start]):
        raise NoPathError(
            f"the goal {goal} cannot be reached from node {start} within {horizon} edges; choose a "
            "longer horizon."
        )
    nodes = [start]
    h = horizon
    while nodes[-1] != goal:
        nodes.append(int(graph.heads[choices[h, nodes[-1]]]))
        h -= 1
    return np.asarray(nodes, dtype=np.int64)


def path_log_probability(
    graph: Graph,
    costs: Any,
    nodes: Any,
    horizon: int | None = None,
    *,
    values: SoftCostToGo | None = None,
) -> float:
    """Log-probability ``-C(path) + V(start)`` of a path under the MaxEnt distribution to its last node.

    The path must be a valid path of ``graph`` that reaches its goal (last node) only at its end
    (:class:`hioc.InvalidDemonstrationError` otherwise). A path longer than ``horizon`` has
    probability zero: returns ``-inf``.
    """
    from hioc.data import Demonstration  # local: a Demonstration validates the path

    check_graph(graph)
    try:
        path = np.asarray(nodes)
    except (ValueError, TypeError):
        path = None
    if path is None or path.ndim != 1 or path.dtype == object:
        raise InvalidParameterError(
            f"nodes must be a 1-D sequence of node ids (one path); got {nodes!r:.60}."
        )
    demo = Demonstration(graph, path)
    c, soft = resolve_soft(graph, costs, demo.goal, horizon, values)
    if soft.horizon is not None and demo.edges.size > soft.horizon:
        return -np.inf
    return float(-c[demo.edges].sum() + soft.values[demo.start])
