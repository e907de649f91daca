"""MaxEnt IOC: the objective against enumeration, gradients against finite differences, recovery."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tests.conftest import enumerate_paths

import hioc
from hioc.estimators.maxent import group_demonstrations, grouped_objective, maxent_objective

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _grid_world(seed: int, size: int = 6, d: int = 3):
    rng = np.random.default_rng(seed)
    feats = rng.uniform(0.2, 1.0, (size, size, d))
    feats[..., 0] = 1.0  # a constant feature keeps every cost positive
    return hioc.Graph.from_grid((size, size), feats, connectivity=8), rng


def _demos_from(graph, weights, pairs, n, rng, horizon=None):
    costs = graph.edge_costs(weights)
    demos = []
    for start, goal in pairs:
        for p in hioc.sample_paths(graph, costs, start, goal, n, rng, horizon):
            demos.append(hioc.Demonstration(graph, p))
    return demos


@SETTINGS
@given(st.integers(0, 10_000), st.sampled_from([None, 4]))
def test_objective_equals_enumerated_nll_and_gradient_matches_fd(seed, horizon):
    rng = np.random.default_rng(seed)
    # A small cyclic graph (brute force needs few paths): 5 nodes, random edges.
    mask = rng.random((5, 5)) < 0.6
    np.fill_diagonal(mask, False)
    mask[0, 4] = True
    tails, heads = np.nonzero(mask)
    graph = hioc.Graph.from_edges(5, tails, heads, rng.uniform(0.5, 1.5, (tails.size, 2)))
    w = rng.uniform(1.5, 3.0, 2)
    costs = graph.edge_costs(w)
    paths = list(enumerate_paths(graph, 0, 4, 4))
    demos = [hioc.Demonstration(graph, np.concatenate([[0], graph.heads[p]])) for p in paths[:3]]
    nll, grad = maxent_objective(w, demos, l2=0.1, horizon=horizon)
    if horizon is not None:
        z = sum(np.exp(-costs[p].sum()) for p in paths)
        ref = np.mean([costs[d.edges].sum() + np.log(z) for d in demos]) + 0.05 * w @ w
        assert nll == pytest.approx(ref, rel=1e-9)
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (
            maxent_objective(w + e, demos, l2=0.1, horizon=horizon)[0]
            - maxent_objective(w - e, demos, l2=0.1, horizon=horizon)[0]
        ) / (2 * h)
        assert grad[j] == pytest.approx(fd, rel=1e-5, abs=1e-7)


@SETTINGS
@given(st.integers(0, 10_000), st.sampled_from(["edge", "node", "sparse node"]))
def test_grouping_sums_the_same_features_as_the_visit_counts(seed, kind):
    """group_demonstrations' per-(graph, goal) feature sums (from the paths' edges alone) equal the
    graph's feature counts of the demonstrations' edge visit counts, and the starts are counted."""
    import scipy.sparse as sp

    rng = np.random.default_rng(seed)
    base, _ = _grid_world(seed, size=5)
    if kind == "edge":
        graph = base
    else:
        nf = rng.uniform(0.0, 2.0, (base.n_nodes, 3)) * (rng.random((base.n_nodes, 3)) < 0.5)
        graph = base.with_features(node_features=sp.csr_matrix(nf) if kind == "sparse node" else nf)
    costs = base.edge_costs(np.array([2.0, 1.0, 1.0]))  # paths to group (same structure)
    goals = rng.choice(graph.n_nodes, 2, replace=False)
    demos = []
    for goal in goals:
        for _ in range(2):  # two starts a goal, three paths each (repeated edges and starts)
            start = int((goal + 1 + rng.integers(graph.n_nodes - 1)) % graph.n_nodes)
            paths = hioc.sample_paths(graph, costs, start, int(goal), 3, rng)
            demos += [hioc.Demonstration(graph, p) for p in paths]
    groups = group_demonstrations(demos)
    assert [g[1] for g in groups] == [int(g) for g in goals]
    for graph_of, goal, starts, feats in groups:
        assert graph_of is graph
        members = [d for d in demos if d.goal == goal]
        visits = np.zeros(graph.n_edges)
        for d in members:
            np.add.at(visits, d.edges, 1.0)
        np.testing.assert_allclose(feats, graph.feature_counts(visits), rtol=1e-13, atol=1e-13)
        np.testing.assert_array_equal(
            starts, np.bincount([d.start for d in members], minlength=graph.n_nodes)
        )


def test_objective_refuses_weights_outside_the_domain():
    graph, _ = _grid_world(0)
    demo = hioc.Demonstration(graph, [0, 1, 2])
    with pytest.raises(hioc.InvalidParameterError, match="non-negative edge costs"):
        maxent_objective(np.array([-1.0, 0.0, 0.0]), [demo])
    # Tiny positive costs on an 8-connected grid: exp(-cost) has spectral radius ~8 > 1.
    with pytest.raises(hioc.DivergenceError, match="partition function is infinite"):
        maxent_objective(np.array([1e-3, 0.0, 0.0]), [demo])
    # the optimisers' view of the same points: an infinite loss to back off from, never NaN loss
    groups = group_demonstrations([demo])
    nll, grad = grouped_objective(np.array([-1.0, 0.0, 0.0]), groups, 1, 0.0, None, 1e-10)
    assert nll == np.inf and np.all(np.isnan(grad))


@pytest.mark.parametrize("optimizer", ["lbfgs", "eg"])
def test_fit_recovers_the_true_weights(optimizer):
    graph, rng = _grid_world(3, size=10)
    true_w = np.array([2.5, 1.0, 3.0])
    pairs = [(0, 99), (9, 90), (45, 99), (90, 9)]
    demos = _demos_from(graph, true_w, pairs, 60, rng)
    model = hioc.MaxEntIOC(optimizer=optimizer, progress=False, max_iter=300, tol=1e-9, step=0.05)
    model.fit(demos)
    cos = model.weights_ @ true_w / np.linalg.norm(model.weights_) / np.linalg.norm(true_w)
    assert cos > 0.99
    # The fitted model explains the data at least as well as the truth (it is the MLE).
    assert model.loss_ <= maxent_objective(true_w, demos)[0] + 1e-9
    # At the optimum, the demonstrated and expected feature counts match (the MaxEnt condition).
    _, grad = maxent_objective(model.weights_, demos)
    assert np.abs(grad).max() < 1e-2 * np.abs(demos[0].feature_counts()).max()
    # Losses in the history never increase for EG (it only accepts decreasing steps).
    losses = [h["loss"] for h in model.history_]
    if optimizer == "eg":
        assert all(b <= a + 1e-12 for a, b in itertools.pairwise(losses))


def test_eg_and_lbfgs_reach_the_same_optimum():
    graph, rng = _grid_world(5, size=8)
    demos = _demos_from(graph, np.array([2.0, 2.0, 1.0]), [(0, 63), (7, 56)], 30, rng)
    a = hioc.MaxEntIOC(optimizer="lbfgs", progress=False, tol=1e-10, max_iter=500).fit(demos)
    b = hioc.MaxEntIOC(optimizer="eg", progress=False, tol=1e-11, max_iter=1000).fit(demos)
    assert a.loss_ == pytest.approx(b.loss_, abs=1e-4)
    np.testing.assert_allclose(a.weights_, b.weights_, rtol=0.05, atol=0.02)


def test_fit_survives_steps_into_the_divergent_region():
    # Demonstrations that wander (long sampled paths) pull the costs down towards the boundary of
    # the finite-Z region; the optimiser must back off there, never return NaN or raise.
    # (An L-BFGS step from init=10 lands on w = 0, where Z diverges; the fit used to stop there
    # at loss 47.9 and call it converged.) Both optimisers must reach the same optimum.
    graph, rng = _grid_world(11, size=6)
    demos = _demos_from(graph, np.array([2.2, 0.1, 0.1]), [(0, 35)], 40, rng)
    fits = {
        opt: hioc.MaxEntIOC(
            optimizer=opt, progress=False, init=np.array([10.0, 10.0, 10.0]), max_iter=300,
            tol=1e-9,
        ).fit(demos)
        for opt in ("lbfgs", "eg")
    }  # fmt: skip
    for model in fits.values():
        assert np.isfinite(model.loss_) and np.all(np.isfinite(model.weights_))
        assert model.loss_ < model.history_[0]["loss"]
    assert fits["lbfgs"].converged_
    assert sum(r["diverged"] for r in fits["lbfgs"].history_) > 0  # it did step past the edge
    assert fits["lbfgs"].loss_ == pytest.approx(fits["eg"].loss_, abs=1e-4)
    np.testing.assert_allclose(fits["lbfgs"].weights_, fits["eg"].weights_, atol=0.05)


def test_finite_horizon_fit_and_prediction(tmp_path):
    graph, rng = _grid_world(2, size=6)
    true_w = np.array([1.5, 1.0, 2.0])
    demos = _demos_from(graph, true_w, [(0, 35)], 40, rng, horizon=12)
    model = hioc.MaxEntIOC(horizon=12, progress=False).fit(demos)
    ll = model.log_likelihood(demos)
    assert np.all(ll <= 0) and np.all(np.isfinite(ll))
    assert -ll.mean() == pytest.approx(model.loss_, rel=1e-6)
    path = model.most_likely_path(graph, 0, 35)
    assert path[0] == 0 and path[-1] == 35 and len(path) - 1 <= 12
    pi = model.policy(graph, 35)
    assert pi.shape == (graph.n_edges,)
    samples = model.sample(graph, 0, 35, 5, np.random.default_rng(0))
    assert all(len(p) - 1 <= 12 for p in samples)
    # Save / load round trip keeps weights, hyperparameters and history.
    saved = model.save(tmp_path / "model")
    loaded = hioc.MaxEntIOC.load(saved)
    np.testing.assert_array_equal(loaded.weights_, model.weights_)
    assert loaded.horizon == 12 and loaded.history_ == model.history_
    np.testing.assert_allclose(loaded.log_likelihood(demos), ll)


def test_node_feature_graphs_fit_like_edge_feature_graphs():
    rng = np.random.default_rng(4)
    cells = rng.uniform(0.5, 1.5, (6, 6, 2))
    cells[..., 0] = 1.0
    g_node = hioc.Graph.from_grid((6, 6), cells, connectivity=4, scale_by_length=False)
    g_edge = hioc.Graph.from_grid((6, 6), cells, connectivity=4, scale_by_length=True)
    assert g_node.feature_kind == "node" and g_edge.feature_kind == "edge"
    nodes = [0, 1, 2, 8, 14, 20, 26, 32, 33, 34, 35]
    w = np.array([2.0, 1.0])
    a = maxent_objective(w, [hioc.Demonstration(g_node, nodes)])
    b = maxent_objective(w, [hioc.Demonstration(g_edge, nodes)])
    assert a[0] == pytest.approx(b[0])  # 4-connected steps have length 1: identical costs
    np.testing.assert_allclose(a[1], b[1])


def test_errors_name_the_problem(tmp_path):
    graph, _ = _grid_world(0)
    demo = hioc.Demonstration(graph, [0, 1, 2])
    with pytest.raises(hioc.InvalidDemonstrationError, match="at least one demonstration"):
        hioc.MaxEntIOC().fit([])
    with pytest.raises(hioc.InvalidDemonstrationError, match="not a hioc.Demonstration"):
        hioc.MaxEntIOC().fit([[0, 1, 2]])
    other = hioc.Graph.from_grid((3, 3), np.ones((3, 3, 2)))
    with pytest.raises(hioc.InvalidDemonstrationError, match="has 2 features but"):
        hioc.MaxEntIOC().fit([demo, hioc.Demonstration(other, [0, 1])])
    with pytest.raises(
        hioc.InvalidParameterError,
        match=r"The 'l2' parameter of MaxEntIOC must be a float in \[0.0, inf\). Got -1 instead.",
    ):
        hioc.MaxEntIOC(l2=-1).fit([demo])
    with pytest.raises(hioc.InvalidParameterError, match="'optimizer' parameter .* 'lbfgs', 'eg'"):
        hioc.MaxEntIOC(optimizer="adam").fit([demo])
    with pytest.raises(hioc.InvalidParameterError, match=r"'init' .* shape \(3,\)"):
        hioc.MaxEntIOC(init=[1.0]).fit([demo])
    for bad in (["a"], [[1.0, 2.0, 3.0]], [1.0, np.nan, 1.0], "ones", True):
        with pytest.raises(hioc.InvalidParameterError, match=r"The 'init' parameter of MaxEntIOC"):
            hioc.MaxEntIOC(init=bad).fit([demo])
    with pytest.raises(hioc.DivergenceError, match="starting weights"):
        hioc.MaxEntIOC(init=[1e-3, 0.0, 0.0]).fit([demo])
    with pytest.raises(hioc.InvalidDemonstrationError, match="more than horizon=1, .* at least 2"):
        hioc.MaxEntIOC(horizon=1).fit([demo])
    with pytest.raises(hioc.NotFittedError, match="call fit"):
        hioc.MaxEntIOC().costs(graph)
    with pytest.raises(hioc.InvalidParameterError, match="no saved model"):
        hioc.MaxEntIOC.load(tmp_path / "missing.npz")
    with pytest.raises(hioc.InvalidDemonstrationError, match="no such edge"):
        hioc.Demonstration(graph, [0, 2])
    with pytest.raises(hioc.InvalidDemonstrationError, match="reaches its goal node 1 at step 0"):
        hioc.Demonstration(graph, [1, 2, 1])


def test_parameter_messages_reject_infinite_and_nan_values():
    graph, _ = _grid_world(0)
    demo = hioc.Demonstration(graph, [0, 1, 2])
    for bad in (np.inf, np.nan):
        with pytest.raises(
            hioc.InvalidParameterError, match=r"'tol' parameter of MaxEntIOC .* \(0.0, inf\)"
        ):
            hioc.MaxEntIOC(tol=bad).fit([demo])


def test_a_float_init_starts_every_weight_there():
    graph, rng = _grid_world(1, size=5)
    demos = _demos_from(graph, np.array([2.0, 1.0, 1.0]), [(0, 24)], 10, rng)
    a = hioc.MaxEntIOC(init=3.0, progress=False, max_iter=30).fit(demos)
    b = hioc.MaxEntIOC(init=np.full(3, 3.0), progress=False, max_iter=30).fit(demos)
    np.testing.assert_array_equal(a.weights_, b.weights_)
    assert a.history_[0]["loss"] == maxent_objective(np.full(3, 3.0), demos)[0]


# ------------------------------------------------------------------------ malformed input (issue 10)
def _tiny():
    g = hioc.Graph.from_grid((4, 4), np.ones((4, 4, 2)), connectivity=4)
    demos = [
        hioc.Demonstration(g, [0, 1, 2, 3, 7, 11, 15]),
        hioc.Demonstration(g, [0, 4, 8, 12, 13, 14, 15]),
    ]
    return g, demos


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda m, g, d: hioc.MaxEntIOC().fit(5), hioc.InvalidDemonstrationError, "got a int"),
        (lambda m, g, d: hioc.MaxEntIOC().fit(True), hioc.InvalidDemonstrationError, "bool"),
        (lambda m, g, d: m.score(1.5), hioc.InvalidDemonstrationError, "got a float"),
        (lambda m, g, d: m.log_likelihood("ab"), hioc.InvalidDemonstrationError, "str"),
        (lambda m, g, d: hioc.MaxEntIOC(init=1e308).fit(d), hioc.InvalidParameterError, "'init'"),
        (lambda m, g, d: hioc.MaxEntIOC(init=10**30).fit(d), hioc.InvalidParameterError, "'init'"),
        (lambda m, g, d: hioc.MaxEntIOC(init=[1e200, 1.0]).fit(d), hioc.InvalidParameterError,
         r"'init' .* \[-1e\+10, 1e\+10\]"),
        (lambda m, g, d: maxent_objective("x", d), hioc.InvalidParameterError, "weights must be"),
        (lambda m, g, d: maxent_objective({}, d), hioc.InvalidParameterError, "weights must be"),
        (lambda m, g, d: maxent_objective(1 + 1j, d), hioc.InvalidParameterError, "weights"),
        (lambda m, g, d: maxent_objective([[1], [1, 2]], d), hioc.InvalidParameterError, "rows"),
        (lambda m, g, d: maxent_objective([1.0], d), hioc.InvalidParameterError, r"shape \(2,\)"),
        (lambda m, g, d: maxent_objective([1.0, np.nan], d), hioc.InvalidParameterError,
         "non-finite"),
        (lambda m, g, d: maxent_objective([1.0, 1.0], 5), hioc.InvalidDemonstrationError, "int"),
        (lambda m, g, d: maxent_objective([1.0, 1.0], d, l2=None), hioc.InvalidParameterError,
         "'l2' parameter of maxent_objective"),
        (lambda m, g, d: maxent_objective([1.0, 1.0], d, l2=np.nan), hioc.InvalidParameterError,
         "'l2'"),
        (lambda m, g, d: maxent_objective([1.0, 1.0], d, horizon="x"), hioc.InvalidParameterError,
         "'horizon'"),
        (lambda m, g, d: maxent_objective([1.0, 1.0], d, tol=-1.0), hioc.InvalidParameterError,
         "'tol'"),
        (lambda m, g, d: m.objective(d, "x"), hioc.InvalidParameterError, "weights must be"),
        (lambda m, g, d: m.costs(None), hioc.InvalidParameterError, "must be a hioc.Graph"),
        (lambda m, g, d: m.costs(hioc.Graph.from_grid((2, 2), np.ones((2, 2, 3)))),
         hioc.InvalidParameterError, "3 features but .* fitted with 2"),
    ],
)  # fmt: skip
def test_malformed_calls_raise_typed_errors_naming_the_argument(call, error, match):
    g, demos = _tiny()
    model = hioc.MaxEntIOC(max_iter=3, progress=False).fit(demos)
    with pytest.raises(error, match=match):
        call(model, g, demos)


def test_weights_outside_the_domain_are_refused_never_nan():
    _, demos = _tiny()
    for w, error in (
        ([-2.0, -2.0], hioc.InvalidParameterError),
        ([1e308, 1e308], hioc.InvalidParameterError),
        ([1e-3, 0.0], hioc.DivergenceError),
    ):
        with pytest.raises(error):
            maxent_objective(w, demos)
    # huge but representable weights: a finite fit from there (no 0 * inf = NaN in the l2 term)
    model = hioc.MaxEntIOC(init=1e10, progress=False, max_iter=5).fit(demos)
    assert np.isfinite(model.loss_) and np.all(np.isfinite(model.weights_))
