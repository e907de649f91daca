"""The undecided case (no certificate, no proof yet) decided with bounded work: the LU's fill is
counted before anything is factored, and beyond the bound a Perron vector estimate and a certified
GMRES solve decide. Reference values and spectral radii come from dense linear algebra."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_divergence import exact_soft_values, spanning_graphs

import hioc
from hioc.neighbours import knn_csr
from hioc.planning import divergence, soft_cost_to_go, spectral
from hioc.planning.divergence import direct_plan, solve_direct
from hioc.roadmap import sample_roadmap

SETTINGS = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)  # the fixture only patches: the same for every input


def _scaled_to(graph, node_cost, goal, target):
    """Node costs on the edges' heads, shifted so that rho(exp(-c)) on the nodes that reach the
    goal (goal removed) is ``target`` (a shift by d scales every weight, so rho, by e^-d)."""
    _, rho = exact_soft_values(graph, node_cost[graph.heads], goal)
    return node_cost[graph.heads] + np.log(rho / target)


@st.composite
def knn_cases(draw):
    """Issue 9's structure: a symmetric k-NN graph of random points in 7-D (a joint-space roadmap),
    random node costs, rho put at 1 +- 10^-u (u in 1..4) by dense eigenvalues."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(20, 150))
    k = draw(st.integers(3, 10))
    indptr, heads, _ = knn_csr(rng.uniform(-1, 1, (n, 7)), min(k, n - 1))
    graph = hioc.Graph(indptr, heads, node_features=np.ones((n, 1)))
    goal = int(rng.integers(n))
    side = draw(st.sampled_from([-1.0, 1.0]))
    target = 1.0 + side * 10.0 ** -draw(st.floats(1.0, 4.0))
    return graph, _scaled_to(graph, rng.uniform(0.5, 2.0, n), goal, target), goal


@pytest.fixture
def no_factoring(monkeypatch):
    """Every direct solve refused (as beyond the fill bound), and splu never called."""
    monkeypatch.setattr("hioc.planning.judge.direct_plan", lambda *a, **k: None)

    def refuse(*args, **kwargs):
        raise AssertionError("a sparse LU was built although its fill was over the bound")

    monkeypatch.setattr(spla, "splu", refuse)


def _check_decision(graph, costs, goal, closeness, max_sweeps=10_000):
    V, rho = exact_soft_values(graph, costs, goal)
    if abs(rho - 1.0) <= 1e-5:
        return  # within rounding of the decision (rare: the cases put rho at 1 +- 1e-4 or more)
    if rho > 1.0:
        with pytest.raises(hioc.DivergenceError, match="partition function diverges"):
            soft_cost_to_go(graph, costs, goal, max_sweeps=max_sweeps)
        return
    try:  # never a false DivergenceError
        soft = soft_cost_to_go(graph, costs, goal, tol=1e-9, max_sweeps=max_sweeps)
    except hioc.ConvergenceError:
        assert 1.0 - rho < closeness  # "too close" only where it is close
        return
    finite = np.isfinite(V)
    np.testing.assert_array_equal(np.isfinite(soft.values), finite)
    np.testing.assert_allclose(soft.values[finite], V[finite], rtol=0, atol=1e-8)


@SETTINGS
@given(knn_cases())
def test_spectral_decision_on_7d_knn_graphs_near_radius_one(no_factoring, case):
    # A small sweep budget: the sweeps are too slow for it at sweep 160, and the spectral solve
    # answers.
    _check_decision(*case, closeness=1e-3, max_sweeps=400)


@SETTINGS
@given(spanning_graphs())
def test_spectral_decision_on_graphs_spanning_hundreds_of_nats(no_factoring, case):
    _check_decision(*case, closeness=1e-3, max_sweeps=400)


def test_arnoldi_estimate_decides_a_roadmap_above_the_dense_size(no_factoring, monkeypatch):
    # ARPACK's path (not the dense eigenvalues) on a 7-D roadmap, both sides of rho = 1.
    monkeypatch.setattr(spectral, "DENSE_MAX", 50)
    graph, node_cost, goal = _roadmap(400)
    for target in (1.002, 0.998):
        _check_decision(graph, _scaled_to(graph, node_cost, goal, target), goal, closeness=0)


def _roadmap(n_nodes, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = -np.pi * np.ones(7), np.pi * np.ones(7)
    rm = sample_roadmap(rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 7), lo, hi, n_nodes=n_nodes,
                        k=10, rng=rng, progress=False)  # fmt: skip
    return rm.graph, rng.uniform(0.5, 2.0, n_nodes), rm.goal_node


def _sparse_rho(graph, node_cost, goal):
    """rho(exp(-c)), c = node_cost[heads], goal removed, by ARPACK on the symmetric similar matrix
    (the k-NN roadmap is symmetric and the cost depends on the head: W D ~ D^1/2 W D^1/2)."""
    n = graph.n_nodes
    keep = np.arange(n) != goal
    W = sp.csr_matrix((np.ones(graph.n_edges), graph.heads, graph.indptr), shape=(n, n))
    half = sp.diags(np.exp(-0.5 * node_cost[keep]))
    S = half @ W[keep][:, keep] @ half
    return float(spla.eigsh(S, k=1, which="LA", return_eigenvectors=False, tol=1e-12)[0])


@pytest.mark.parametrize("target", [1.001, 0.999])
def test_issue_9_roadmap_is_decided_without_the_huge_lu(monkeypatch, target):
    """The reproduced stall at a size the suite affords: a 7-D roadmap (k = 10) whose costs put
    rho at 1.001 or 0.999, where no row-sum certificate holds and the sweeps stall. At 20,000
    nodes splu of I - C ran > 20 min to 0.8 GB; here the fill bound is lowered so that the
    3,000-node system is over it too: the decision must come without any factor."""
    graph, node_cost, goal = _roadmap(3000)
    costs = node_cost[graph.heads] + np.log(_sparse_rho(graph, node_cost, goal) / target)
    assert direct_plan(graph.indptr, graph.heads, max_fill=200_000) is None  # counted only
    reference = None
    if target < 1:
        reference = soft_cost_to_go(graph, costs, goal, tol=1e-10).values  # sweeps or LU
    monkeypatch.setattr("hioc.planning.judge.direct_plan",
                        lambda i, c: direct_plan(i, c, max_fill=200_000))  # fmt: skip
    monkeypatch.setattr(spla, "splu", lambda *a, **k: pytest.fail("an LU over the bound"))
    if target > 1:
        with pytest.raises(hioc.DivergenceError, match="spectral radius >= 1.00"):
            soft_cost_to_go(graph, costs, goal)
    else:
        soft = soft_cost_to_go(graph, costs, goal, tol=1e-9)
        np.testing.assert_allclose(soft.values, reference, rtol=0, atol=2e-9)


def test_the_fill_count_is_the_size_of_the_factor_built():
    # The count is exact: the LU built in the plan's order has plan.fill entries in each triangle.
    for graph in (
        hioc.Graph.from_grid((30, 30), np.ones((30, 30, 1)), connectivity=8),
        _roadmap(600)[0],
    ):
        n = graph.n_nodes
        plan = direct_plan(graph.indptr, graph.heads)
        assert plan is not None and n <= plan.fill <= n * (n + 1) // 2
        coef = np.full(graph.n_edges, 0.5 / graph.out_degree.max())
        A = sp.identity(n, format="csr") - sp.csr_matrix((coef, graph.heads, graph.indptr), (n, n))
        lu = spla.splu(A[plan.perm][:, plan.perm].tocsc(), permc_spec="NATURAL",
                       diag_pivot_thresh=0.0, options={"SymmetricMode": True})  # fmt: skip
        assert lu.L.nnz == plan.fill and lu.U.nnz == plan.fill
        rhs = np.random.default_rng(0).uniform(size=n)
        sol = solve_direct(graph.indptr, graph.heads, coef, rhs, relative=False, plan=plan)
        np.testing.assert_allclose(A @ sol.x, rhs, rtol=0, atol=1e-12)
    # Over the bound: None after counting at most max_fill entries, and nothing is factored.
    graph = _roadmap(2000)[0]
    assert direct_plan(graph.indptr, graph.heads, max_fill=100_000) is None
    assert direct_plan(graph.indptr, graph.heads, max_flops=1e6) is None


def test_a_direct_solve_over_the_bound_builds_nothing(monkeypatch):
    graph = _roadmap(2000)[0]
    monkeypatch.setattr(divergence, "direct_plan", lambda i, c: direct_plan(i, c, max_fill=10**5))
    monkeypatch.setattr(spla, "splu", lambda *a, **k: pytest.fail("an LU over the bound"))
    sol = solve_direct(graph.indptr, graph.heads, np.full(graph.n_edges, 0.01),
                       np.ones(graph.n_nodes), relative=False)  # fmt: skip
    assert sol.x is None and sol.refused
