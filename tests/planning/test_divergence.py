"""The divergence decision: never a false DivergenceError, never a value where Z is infinite.

Reference values come from dense linear algebra on the scaled system (independent of the engine's
sweeps and sparse solves); spectral radii from numpy's eigenvalues.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

import hioc
from hioc.planning import expected_edge_visits, soft_cost_to_go
from hioc.planning.divergence import growth_lower_bound, row_sum_bound

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def five_action_grid(side: int, seed: int = 0):
    """Issue 9's grid: stay + 4 moves (a move into a wall stays), state costs U(2, 8), goal in the
    centre, one edge per distinct successor with cost ``cost(s) - log m`` for m merged actions."""
    return five_action_rect(side, side, (side // 2, side // 2), seed)


def five_action_rect(rows: int, cols: int, goal: tuple[int, int], seed: int = 0):
    """The same grid on ``rows x cols`` with the goal at cell ``goal``."""
    rng = np.random.default_rng(seed)
    n = rows * cols
    cost = rng.uniform(2, 8, n)
    r, c = np.divmod(np.arange(n), cols)
    succ = [np.arange(n)]
    for dr, dc in [(-1, 0), (1, 0), (0, -1), (0, 1)]:
        rr, cc = r + dr, c + dc
        ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        succ.append(np.where(ok, rr * cols + cc, np.arange(n)))
    key = np.repeat(np.arange(n), 5) * n + np.stack(succ, 1).ravel()
    keys, m = np.unique(key, return_counts=True)
    tails, heads = np.divmod(keys, n)
    graph = hioc.Graph.from_edges(n, tails, heads, np.ones((tails.size, 1)))
    return graph, cost[tails] - np.log(m), goal[0] * cols + goal[1]


def exact_soft_values(graph: hioc.Graph, costs: np.ndarray, goal: int):
    """``V = -log Z`` and the spectral radius, by dense linear algebra on ``y = exp(J - V)``.

    ``A[s, t] = sum_e exp(J(s) - c_e - J(t))`` (all terms <= 1, no underflow however large the
    values), ``y = A y + e_goal`` with the goal row empty. ``rho(A) = rho(exp(-c))`` on the nodes
    that reach the goal (a diagonal similarity).
    """
    n = graph.n_nodes
    J = dijkstra(graph.reverse_adjacency(costs), directed=True, indices=goal)
    R = np.flatnonzero(np.isfinite(J))
    pos = np.full(n, -1)
    pos[R] = np.arange(R.size)
    A = np.zeros((R.size, R.size))
    for e in range(graph.n_edges):
        s, t = int(graph.tails[e]), int(graph.heads[e])
        if s != goal and pos[s] >= 0 and pos[t] >= 0:
            A[pos[s], pos[t]] += np.exp(J[s] - costs[e] - J[t])
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if R.size else 0.0
    V = np.full(n, np.inf)
    if rho < 1.0:
        b = np.zeros(R.size)
        b[pos[goal]] = 1.0
        # Dense LU with iterative refinement: the scaling exp(J) makes the system badly conditioned
        # normwise, and refinement restores the componentwise accuracy.
        M = np.eye(R.size) - A
        lu = scipy.linalg.lu_factor(M)
        y = scipy.linalg.lu_solve(lu, b)
        for _ in range(5):
            y += scipy.linalg.lu_solve(lu, b - M @ y)
        V[R] = J[R] - np.log(y)
    return V, rho


@st.composite
def spanning_graphs(draw):
    """A random digraph (the loops decide rho) behind a long chain of costly edges, so that values
    span hundreds of nats; costs scaled to put rho on either side of one."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n_core = draw(st.integers(3, 25))
    n_chain = draw(st.sampled_from([0, 5, 60]))
    p = draw(st.floats(0.1, 0.6))
    mask = rng.random((n_core, n_core)) < p
    tails, heads = [list(x) for x in np.nonzero(mask)]  # self-loops allowed
    # The chain: node n_core + i -> n_core + i + 1 -> ... -> a core node.
    for i in range(n_chain):
        tails.append(n_core + i)
        heads.append(n_core + i + 1 if i + 1 < n_chain else int(rng.integers(n_core)))
    n = n_core + n_chain
    if not tails:
        tails, heads = [0], [n - 1]
    graph = hioc.Graph.from_edges(n, tails, heads, np.ones((len(tails), 1)))
    level = draw(st.floats(-1.0, 3.0))
    costs = np.exp(level) * rng.uniform(0.2, 1.8, graph.n_edges)
    costs[graph.tails >= n_core] = rng.uniform(5.0, 10.0, int((graph.tails >= n_core).sum()))
    goal = int(rng.integers(n_core))
    return graph, costs, goal


@SETTINGS
@given(spanning_graphs())
def test_divergence_decided_by_the_spectral_radius(case):
    graph, costs, goal = case
    V, rho = exact_soft_values(graph, costs, goal)
    assume(abs(rho - 1.0) > 0.01)
    if rho > 1.0:
        with pytest.raises(hioc.DivergenceError, match="partition function diverges"):
            soft_cost_to_go(graph, costs, goal)
        return
    soft = soft_cost_to_go(graph, costs, goal, tol=1e-10)  # never a false DivergenceError
    finite = np.isfinite(V)
    np.testing.assert_array_equal(np.isfinite(soft.values), finite)
    # Log-space correctness across hundreds of nats: absolute agreement on every node.
    np.testing.assert_allclose(soft.values[finite], V[finite], rtol=0, atol=1e-7)


@SETTINGS
@given(spanning_graphs())
def test_the_certificate_and_the_evidence_are_proven_bounds(case):
    graph, costs, goal = case
    _, rho = exact_soft_values(graph, costs, goal)
    reach = graph.reaching(goal)
    assert row_sum_bound(graph, costs, goal, reach) >= rho - 1e-9
    rng = np.random.default_rng(int(costs.size))
    log_x = np.where(reach, rng.normal(0, 2, graph.n_nodes), -np.inf)
    theta, _ = growth_lower_bound(graph, costs, goal, log_x)
    assert theta <= rho + 1e-9


@pytest.mark.parametrize(
    "shape, goal",
    [
        ((200, 200), (100, 100)),
        # Deep grids (hop depth 800-1,100 from a corner goal): for 240-330 sweeps the relative
        # changes stay near 0.8 while the climb crosses the grid; a rate read off them at sweep 160
        # once called these "too close to divergence" (as issue 9's side-1,000 grid).
        ((100, 1000), (0, 0)),
        ((400, 400), (0, 0)),
    ],
)
def test_issue_9_grid_is_solved_not_called_divergent(shape, goal):
    graph, costs, goal = five_action_rect(*shape, goal)
    reach = graph.reaching(goal)
    # Every node's out-weights sum to at most 5 e^-2: Z is provably finite.
    assert row_sum_bound(graph, costs, goal, reach) <= 5 * np.exp(-2) + 1e-12
    soft = soft_cost_to_go(graph, costs, goal)
    v = soft.values
    assert np.all(np.isfinite(v)) and np.all(v <= hioc.cost_to_go(graph, costs, goal).values + 1e-9)
    # The soft Bellman equation holds at every node (the fixed point, to the tolerance).
    terms = -(costs + v[graph.heads])
    m = np.full(graph.n_nodes, -np.inf)
    np.maximum.at(m, graph.tails, terms)
    acc = np.bincount(graph.tails, weights=np.exp(terms - m[graph.tails]), minlength=graph.n_nodes)
    bellman = -(m + np.log(acc))
    bellman[goal] = 0.0
    np.testing.assert_allclose(v, bellman, rtol=0, atol=1e-7)


def _two_nodes(loop_cost: float):
    # Node 0 with a self-loop and an exit of cost 1 to the goal 1: rho = exp(-loop_cost),
    # Z(0) = e^-1 / (1 - rho), V(0) = 1 + log(1 - rho).
    graph = hioc.Graph.from_edges(2, [0, 0], [0, 1], np.ones((2, 1)))
    costs = np.where(graph.heads == 0, loop_cost, 1.0)
    return graph, costs


def test_issue_10_near_divergence_is_solved_exactly():
    graph, costs = _two_nodes(1e-3)
    soft = soft_cost_to_go(graph, costs, 1)
    assert soft.values[0] == pytest.approx(1 + np.log(-np.expm1(-1e-3)), abs=1e-9)
    assert soft.values[0] == pytest.approx(-5.908, abs=5e-4)
    visits = expected_edge_visits(graph, costs, 0, 1)
    rho = np.exp(-1e-3)  # 1 - rho = 1e-3: the loop is taken rho / (1 - rho) times on average
    np.testing.assert_allclose(visits[graph.heads == 0], rho / (1 - rho), rtol=1e-9)
    np.testing.assert_allclose(visits[graph.heads == 1], 1.0, rtol=1e-9)


def test_too_close_to_divergence_says_so_with_the_rate():
    graph, costs = _two_nodes(1e-10)  # rho = 1 - 1e-10: float64 costs cannot give V to 1e-8
    with pytest.raises(hioc.ConvergenceError, match="too close to divergence to solve to tol") as e:
        soft_cost_to_go(graph, costs, 1)
    assert "rate" in str(e.value)
    with pytest.raises(hioc.DivergenceError, match="spectral radius >= 1"):
        soft_cost_to_go(graph, np.where(graph.heads == 0, 0.0, 1.0), 1)


def test_divergent_grid_is_detected_quickly():
    graph = hioc.Graph.from_grid((60, 60), np.ones((60, 60, 1)), connectivity=8)
    with pytest.raises(hioc.DivergenceError, match="spectral radius"):
        soft_cost_to_go(graph, np.full(graph.n_edges, 1.5), 0)  # 8 e^-1.5 = 1.8 per node


@pytest.mark.parametrize("low", [0.8, 1.0, 1.15, 1.2, 1.3, 1.6])
def test_uncertified_grids_decided_right_on_both_sides(low):
    # Random costs on an 8-connected grid: many out-weight row sums exceed one (no cheap
    # certificate), and rho falls from 1.39 to 0.63 over these levels.
    graph = hioc.Graph.from_grid((25, 25), np.ones((25, 25, 1)), connectivity=8)
    costs = np.random.default_rng(1).uniform(low, low + 2.5, graph.n_edges)
    V, rho = exact_soft_values(graph, costs, 0)
    assert row_sum_bound(graph, costs, 0, graph.reaching(0)) > 1.0
    if rho > 1.0:
        with pytest.raises(hioc.DivergenceError, match="partition function diverges"):
            soft_cost_to_go(graph, costs, 0)
    else:
        np.testing.assert_allclose(soft_cost_to_go(graph, costs, 0).values, V, rtol=0, atol=2e-8)
