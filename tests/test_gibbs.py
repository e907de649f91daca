"""Gibbs IOC / IOHC (paper 000): the paper's bounds, convexity, gradients and bad input."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hioc
from hioc import (
    Decision,
    DecisionSet,
    GibbsIOC,
    decisions_from_path,
    expert_augmentation_loss,
    gibbs_nll,
    gibbs_policy,
    perceptron_loss,
    soft_backup_loss,
)
from hioc.decision_set import optimal_feature_counts
from hioc.errors import (
    HiocError,
    InvalidDemonstrationError,
    InvalidParameterError,
    NoPathError,
    NotFittedError,
)
from hioc.planning import cost_to_go
from hioc.value_features import (
    AngleHistory,
    FunctionValueFeatures,
    RevisitedIntersection,
    RevisitedSegment,
    StackedValueFeatures,
)

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
LOSSES = [gibbs_nll, perceptron_loss, expert_augmentation_loss, soft_backup_loss]
VALUE_FEATURES = StackedValueFeatures(AngleHistory(2), RevisitedIntersection(), RevisitedSegment())


# ---------------------------------------------------------------------------- random instances
def _instance(seed: int, d: int = 3, node_features: bool = False, n_trips: int = 3):
    """A random 8-connected grid with random positive features and random trips to one goal.

    Trips are biased random walks (each step the shortest-path move with prob. 0.6, else a random
    out-edge), so they wander, revisit nodes and disagree with the shortest path.
    """
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(3, 6)), int(rng.integers(3, 6))
    cells = rng.uniform(0.1, 1.0, (h, w, d))
    graph = hioc.Graph.from_grid((h, w), cells, scale_by_length=not node_features)
    goal = int(rng.integers(0, h * w))
    tree = cost_to_go(graph, graph.edge_costs(np.ones(d)), goal)
    demos = []
    for _ in range(n_trips):
        start = int(rng.integers(0, h * w))
        if start == goal:
            start = (goal + 1) % (h * w)
        path = [start]
        while path[-1] != goal and len(path) < 40:
            u = path[-1]
            succ = graph.successors(u)
            succ = succ[succ != goal] if rng.random() >= 0.6 and succ.size > 1 else succ
            nxt = int(tree.next_node[u]) if rng.random() < 0.6 else int(rng.choice(succ))
            path.append(nxt)
        while path[-1] != goal:  # finish along the shortest path
            path.append(int(tree.next_node[path[-1]]))
        demos.append(hioc.Demonstration(graph, np.asarray(path)))
    return graph, demos, rng


def _weights(data: DecisionSet, rng: np.random.Generator, value: bool = True) -> np.ndarray:
    wv = rng.normal(size=data.n_value_features) if value else np.zeros(data.n_value_features)
    return np.concatenate([wv, rng.uniform(0.2, 3.0, data.n_cost_features)])


def _finite_difference(fun, data, w, eps=1e-6):
    return np.array(
        [
            (fun(data, w + eps * e)[0] - fun(data, w - eps * e)[0]) / (2 * eps)
            for e in np.eye(w.size)
        ]
    )


seeds = st.integers(0, 2**31 - 1)


def _reference_policy(decision: Decision, wv: np.ndarray, wc: np.ndarray, vf) -> np.ndarray:
    """Eq. 2 computed independently: edge costs by hand, J by networkx Dijkstra."""
    graph = decision.graph
    if graph.feature_kind == "edge":
        costs = np.asarray(graph.edge_features @ wc).ravel()
    else:
        costs = np.asarray(graph.node_features @ wc).ravel()[graph.heads]
    G = nx.DiGraph()
    G.add_nodes_from(range(graph.n_nodes))
    for e in range(graph.n_edges):
        G.add_edge(int(graph.tails[e]), int(graph.heads[e]), weight=float(costs[e]))
    to_goal = nx.single_source_dijkstra_path_length(G.reverse(copy=True), decision.goal)
    energy = np.array(
        [costs[a].sum() + to_goal[int(graph.heads[a[-1]])] for a in decision.actions], dtype=float
    )
    if vf is not None:
        energy += np.asarray(vf(decision)) @ wv
    q = np.exp(-(energy - energy.min()))
    return q / q.sum()


# ---------------------------------------------------------------------------------- the policy
@SETTINGS
@given(seeds, st.booleans())
def test_policy_matches_an_independent_dijkstra(seed, node_features):
    graph, demos, rng = _instance(seed, node_features=node_features)
    data = DecisionSet(demos, VALUE_FEATURES)
    w = _weights(data, rng)
    wv, wc = data.split_weights(w)
    costs = graph.edge_costs(wc)
    for dec, p in zip(data.decisions, gibbs_policy(data, w), strict=True):
        # Eq. 2 independently (networkx Dijkstra), and through F* (w_c . F* = C + J).
        np.testing.assert_allclose(p, _reference_policy(dec, wv, wc, VALUE_FEATURES), rtol=1e-9)
        fstar = optimal_feature_counts(graph, costs, dec.goal, dec.actions)
        energy = VALUE_FEATURES(dec) @ wv + fstar @ wc
        q = np.exp(-(energy - energy.min()))
        np.testing.assert_allclose(p, q / q.sum(), rtol=1e-9)


@SETTINGS
@given(seeds, st.booleans())
def test_fstar_from_one_tree_equals_dijkstra_per_action(seed, node_features):
    graph, _, rng = _instance(seed, node_features=node_features)
    wc = rng.uniform(0.1, 2.0, graph.n_features)
    costs = graph.edge_costs(wc)
    goal = int(rng.integers(0, graph.n_nodes))
    G = nx.DiGraph()
    for e in range(graph.n_edges):
        G.add_edge(int(graph.tails[e]), int(graph.heads[e]), weight=costs[e], e=e)
    feats = (
        graph.edge_features if graph.feature_kind == "edge" else graph.node_features[graph.heads]
    )
    # Actions: every edge, and every two-edge path, from a random node.
    node = int(rng.integers(0, graph.n_nodes))
    actions = [np.array([e]) for e in range(graph.indptr[node], graph.indptr[node + 1])]
    for e in range(graph.indptr[node], graph.indptr[node + 1]):
        v = int(graph.heads[e])
        actions += [np.array([e, f]) for f in range(graph.indptr[v], graph.indptr[v + 1])]
    fstar = optimal_feature_counts(graph, costs, goal, actions)
    for a, f in zip(actions, fstar, strict=True):
        end = int(graph.heads[a[-1]])
        path = nx.dijkstra_path(G, end, goal)  # one Dijkstra per action (the reference)
        edges = [G.edges[u, v]["e"] for u, v in itertools.pairwise(path)]
        ref = feats[a].sum(axis=0) + feats[edges].sum(axis=0)
        # w_c . F*(o, a) = C(o, a) + J(T(o, a))
        assert np.isclose(f @ wc, costs[a].sum() + nx.dijkstra_path_length(G, end, goal))
        np.testing.assert_allclose(f, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kind", ["node", "edge"])
def test_fstar_with_many_sparse_features_never_densifies_per_edge(kind):
    """F* on 28k edges x 400 sparse features: no (E, d) array (90 MB here), exact values."""
    import tracemalloc

    import scipy.sparse as sp

    base = hioc.Graph.from_grid((60, 60), np.ones((60, 60, 1)), scale_by_length=False)
    d = 400
    n_rows = base.n_nodes if kind == "node" else base.n_edges
    feats = sp.random(n_rows, d, density=0.01, random_state=1, format="csr")
    feats = (feats + sp.hstack([sp.csr_matrix((n_rows, d - 1)), np.ones((n_rows, 1))])).tocsr()
    if kind == "node":
        graph = base.with_features(node_features=feats)
    else:
        graph = base.with_features(feats)
    wc = np.random.default_rng(2).uniform(0.5, 1.5, d)
    costs = graph.edge_costs(wc)
    goal, node = 60 * 59 + 59, 61
    actions = [np.array([e]) for e in range(graph.indptr[node], graph.indptr[node + 1])]
    cost_to_go(graph, costs, goal)  # warm the graph's cached structure outside the measurement
    tracemalloc.start()
    fstar = optimal_feature_counts(graph, costs, goal, actions)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < graph.n_edges * d * 8 / 10, f"peak {peak / 1e6:.1f} MB"
    # Reference: per action, networkx Dijkstra and the features of the entered nodes / edges.
    G = nx.DiGraph()
    for e in range(graph.n_edges):
        G.add_edge(int(graph.tails[e]), int(graph.heads[e]), weight=costs[e], e=e)
    dense = feats.toarray()
    for a, f in zip(actions, fstar, strict=True):
        path = nx.dijkstra_path(G, int(graph.heads[a[0]]), goal)
        edges = [int(a[0])] + [G.edges[u, v]["e"] for u, v in itertools.pairwise(path)]
        rows = graph.heads[edges] if kind == "node" else edges
        np.testing.assert_allclose(f, dense[rows].sum(axis=0), rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------------------------ the bounds
@SETTINGS
@given(seeds)
def test_theorem_3_2_almost_convexity(seed):
    """h(w) <= l(w) <= h(w) + sum_t log|A_t| per trajectory (w_v = 0), Thm 3.2.

    (The theorem states the weaker ``h + |xi| log n`` with ``n`` the largest action set, which
    follows from this one since ``|A_t| <= n``.)
    """
    graph, demos, rng = _instance(seed)
    for demo in demos:
        data = DecisionSet([demo])
        w = _weights(data, rng)
        h = perceptron_loss(data, w)[0]
        l = gibbs_nll(data, w)[0]
        assert h >= -1e-9
        # The bound's slack term from the graph itself, not from the DecisionSet's own arrays.
        log_sizes = sum(np.log(graph.out_degree[u]) for u in demo.nodes[:-1])
        assert h - 1e-9 <= l <= h + log_sizes + 1e-9


@SETTINGS
@given(seeds)
def test_eq_9_soft_backup_sandwich(seed):
    """h <= l~ <= l <= h + |xi| log|A| with w_v = 0 (the order that holds; see test below)."""
    _graph, demos, rng = _instance(seed)
    data = DecisionSet(demos)
    w = _weights(data, rng)
    h, l, lt = perceptron_loss(data, w)[0], gibbs_nll(data, w)[0], soft_backup_loss(data, w)[0]
    assert h - 1e-9 <= lt <= l + 1e-9 <= h + data.log_n_actions.sum() + 2e-9


def test_eq_9_as_printed_fails_soft_backup_is_below_the_nll():
    """The paper prints l <= l~; on a two-step trip the soft backup is strictly below l."""
    # Chain 0 -> 1 -> 2 (goal) with detours 0 -> 3 -> 2 and 1 -> 3.
    graph = hioc.Graph.from_edges(4, [0, 0, 1, 1, 3], [1, 3, 2, 3, 2], np.ones((5, 1)))
    data = DecisionSet([hioc.Demonstration(graph, np.array([0, 1, 2]))])
    w = np.array([1.0])
    l, lt = gibbs_nll(data, w)[0], soft_backup_loss(data, w)[0]
    assert lt < l - 1e-3
    # And by hand: J(1) = 1, J(3) = 1; softmin at 1 over {1, 2} = -log(e^-1 + e^-2).
    s1 = -np.log(np.exp(-1) + np.exp(-2))
    j_tilde_0 = -np.log(np.exp(-2) + np.exp(-(1 + s1)))
    assert np.isclose(lt, 2.0 - j_tilde_0)


@SETTINGS
@given(seeds, st.booleans())
def test_expert_augmentation_upper_bounds_the_nll(seed, with_values):
    _graph, demos, rng = _instance(seed)
    data = DecisionSet(demos, VALUE_FEATURES if with_values else None)
    w = _weights(data, rng)
    assert expert_augmentation_loss(data, w)[0] >= gibbs_nll(data, w)[0] - 1e-9


# ------------------------------------------------------------------------------------- convexity
def _convex_along(fun, data, a, b, n=9):
    ts = np.linspace(0.0, 1.0, n)
    vals = np.array([fun(data, (1 - t) * a + t * b)[0] for t in ts])
    second = vals[:-2] - 2 * vals[1:-1] + vals[2:]
    scale = 1e-9 * max(1.0, np.abs(vals).max())
    return bool(np.all(second >= -scale))


@SETTINGS
@given(seeds)
def test_nll_convex_in_value_weights_with_cost_weights_fixed(seed):
    _graph, demos, rng = _instance(seed)
    data = DecisionSet(demos, VALUE_FEATURES)
    wc = rng.uniform(0.2, 3.0, data.n_cost_features)
    k = data.n_value_features
    for _ in range(3):
        a = np.concatenate([rng.normal(scale=3, size=k), wc])
        b = np.concatenate([rng.normal(scale=3, size=k), wc])
        assert _convex_along(gibbs_nll, data, a, b)


@SETTINGS
@given(seeds)
def test_surrogates_convex_along_random_lines(seed):
    _graph, demos, rng = _instance(seed)
    data = DecisionSet(demos, VALUE_FEATURES)
    for fun in (perceptron_loss, expert_augmentation_loss, soft_backup_loss):
        a, b = _weights(data, rng), _weights(data, rng)
        assert _convex_along(fun, data, a, b), fun.__name__


def test_nll_is_not_convex_in_cost_weights_somewhere():
    """The NLL itself is only almost-convex in w_c (Sec. 3): a line where convexity fails exists."""
    found = False
    for seed in range(40):
        _graph, demos, rng = _instance(seed)
        data = DecisionSet(demos)
        a, b = _weights(data, rng), _weights(data, rng)
        if not _convex_along(gibbs_nll, data, a, b, n=41):
            found = True
            break
    assert found


# ------------------------------------------------------------------------------------- gradients
@SETTINGS
@given(seeds, st.booleans(), st.sampled_from(LOSSES))
def test_gradients_match_finite_differences(seed, node_features, fun):
    _graph, demos, rng = _instance(seed, node_features=node_features)
    data = DecisionSet(demos, VALUE_FEATURES)
    w = _weights(data, rng)
    _, grad = fun(data, w)
    np.testing.assert_allclose(grad, _finite_difference(fun, data, w), rtol=1e-5, atol=1e-5)


def test_nll_gradient_with_l2_and_the_explicit_formula(rng):
    graph, demos, rng = _instance(7)
    data = DecisionSet(demos, VALUE_FEATURES)
    w = _weights(data, rng)
    loss, grad = gibbs_nll(data, w, l2=0.7)
    loss0, grad0 = gibbs_nll(data, w)
    assert np.isclose(loss, loss0 + 0.35 * w @ w)
    np.testing.assert_allclose(grad, grad0 + 0.7 * w)
    # Sec. 2.3: sum_t G(o_t, a_t) - E_p[G] with G = (f_v; F*) built explicitly.
    _wv, wc = data.split_weights(w)
    costs = graph.edge_costs(wc)
    ref = np.zeros_like(w)
    for dec, p in zip(data.decisions, gibbs_policy(data, w), strict=True):
        G = np.hstack(
            [VALUE_FEATURES(dec), optimal_feature_counts(graph, costs, dec.goal, dec.actions)]
        )
        ref += G[dec.chosen] - p @ G
    np.testing.assert_allclose(grad0, ref, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("scale", [1e-3, 0.5, 2.0, 1e3])
def test_learnt_dijkstra_limits_keep_values_exact(scale):
    """Each call bounds Dijkstra by a limit learnt from the last; a jump in w must not change l."""
    _, demos, rng = _instance(9)
    data = DecisionSet(demos, VALUE_FEATURES)
    w = _weights(data, rng)
    gibbs_nll(data, w)  # learns limits for w
    w2 = w.copy()
    w2[data.n_value_features :] *= scale
    for fun in LOSSES:
        fresh = DecisionSet(demos, VALUE_FEATURES)
        (l1, g1), (l2, g2) = fun(data, w2), fun(fresh, w2)
        assert np.isclose(l1, l2, rtol=1e-12) and np.allclose(g1, g2, rtol=1e-10)
        fun(data, w)


def test_evaluation_without_trees_has_the_same_values():
    """The policy's evaluation (trees=False) skips the path unions; C and J are the same, to the
    bit, whether searched afresh, with a learnt limit or taken from the last evaluation."""
    _, demos, rng = _instance(4)
    data = DecisionSet(demos, VALUE_FEATURES)
    wc = _weights(data, rng)[data.n_value_features :]
    full, lean = data.evaluate(wc), DecisionSet(demos, VALUE_FEATURES).evaluate(wc, trees=False)
    again = data.evaluate(wc, trees=False)  # the same w_c again: the last evaluation's values
    data.evaluate(2.0 * wc)
    other = data.evaluate(wc, trees=False)  # another w_c in between: a new (bounded) search
    assert len(full.trees) == len(data.groups) and lean.trees == again.trees == other.trees == []
    for name in ("action_cost", "end_value", "node_value"):
        for ev in (lean, again, other):
            np.testing.assert_array_equal(getattr(ev, name), getattr(full, name))
            assert not getattr(ev, name).flags.writeable


def test_single_action_decisions_and_sparse_node_features():
    """A decision with one candidate (log alpha = -inf in Algorithm 2) and sparse node features."""
    import scipy.sparse as sp

    rng = np.random.default_rng(3)
    # 0 -> 1 -> 2 -> 3 (goal), detours 0 -> 4 -> 3 and 1 -> 4; node 2 has a single out-edge.
    tails, heads = [0, 1, 2, 0, 4, 1], [1, 2, 3, 4, 3, 4]
    feats = sp.random(5, 6, density=0.5, random_state=3, format="csr") + sp.eye(5, 6)
    graph = hioc.Graph.from_edges(5, tails, heads, node_features=feats)
    data = DecisionSet([hioc.Demonstration(graph, np.array([0, 1, 2, 3]))])
    assert data.offsets[-1] - data.offsets[-2] == 1  # node 2: one action
    w = rng.uniform(0.2, 2.0, 6)
    for fun in LOSSES:
        loss, grad = fun(data, w)
        assert np.isfinite(loss)
        np.testing.assert_allclose(grad, _finite_difference(fun, data, w), rtol=1e-6, atol=1e-7)


def test_generalised_actions_short_trajectories():
    """Actions as two-edge paths (Sec. 2.2): policy matches networkx, gradient matches FD."""
    graph, _, rng = _instance(3)
    goal = graph.n_nodes - 1
    decisions = []
    for node in range(graph.n_nodes - 1):
        paths = []
        for e in range(graph.indptr[node], graph.indptr[node + 1]):
            v = int(graph.heads[e])
            if v == goal:
                paths.append([node, v])
                continue
            paths += [[node, v, int(t)] for t in graph.successors(v)]
        decisions.append(
            Decision.from_node_paths(graph, goal, paths, int(rng.integers(len(paths))))
        )
    vf = AngleHistory(1)
    data = DecisionSet(decisions, vf)
    w = _weights(data, rng)
    wv, wc = data.split_weights(w)
    for dec, p in zip(decisions, gibbs_policy(data, w), strict=True):
        np.testing.assert_allclose(p, _reference_policy(dec, wv, wc, vf), rtol=1e-9)
    np.testing.assert_allclose(
        gibbs_nll(data, w)[1], _finite_difference(gibbs_nll, data, w), rtol=1e-5, atol=1e-5
    )


# ------------------------------------------------------------------------------------- estimator
def test_fit_three_stages_and_history():
    graph, demos, _ = _instance(11, n_trips=5)
    model = GibbsIOC(value_features=VALUE_FEATURES, max_iter=40, q_feature=True).fit(demos)
    stages = [h["stage"] for h in model.history_]
    assert stages[0] == "stage1" and "stage2" in stages and stages[-1] == "stage3"
    r = model.stage_results_
    # Stage 2 starts from stage 1's model (q weight 1, w_v = 0) and can only improve on it, and
    # stage 3 on stage 2.
    assert np.isclose(r["stage2"].history[0]["loss"], r["stage1"].loss)
    assert r["stage3"].loss <= r["stage2"].loss + 1e-9 <= r["stage1"].loss + 2e-9
    assert np.isclose(model.loss_, r["stage3"].loss)
    assert model.weights_.shape == (VALUE_FEATURES.n_features + graph.n_features,)
    assert np.all(model.cost_weights_ > 0)
    data = DecisionSet(demos, VALUE_FEATURES)
    assert data.n_trajectories == 5  # loss_ is the mean NLL per trajectory
    assert np.isclose(model.loss_, gibbs_nll(data, model.weights_)[0] / 5)


@pytest.mark.parametrize("init", ["perceptron", "expert_augmentation", "soft_backup"])
@pytest.mark.parametrize("optimizer", ["eg", "lbfgs"])
def test_fit_from_each_surrogate_and_optimizer(init, optimizer):
    graph, demos, _ = _instance(5)
    model = GibbsIOC(surrogate_init=init, optimizer=optimizer, max_iter=25).fit(demos)
    # Stage 1 starts where the surrogate stopped and only improves the NLL from there.
    x0 = model.stage_results_[f"init:{init}"].x
    at_init = gibbs_nll(DecisionSet(demos), np.maximum(x0, 1e-12))[0]
    assert model.loss_ <= at_init + 1e-9
    if init != "perceptron":  # the perceptron's minimiser is degenerate (w_c -> 0, footnote 2)
        assert model.loss_ < gibbs_nll(DecisionSet(demos), np.ones(graph.n_features))[0]
    assert np.all(model.cost_weights_ >= 0)
    assert model.history_[0] == {**model.history_[0], "iteration": 0, "stage": f"init:{init}"}


def test_predict_score_save_load(tmp_path):
    _, demos, _ = _instance(2)
    model = GibbsIOC(value_features=VALUE_FEATURES, max_iter=15).fit(demos)
    path = model.save(tmp_path / "model")
    assert path.suffix == ".npz"
    again = GibbsIOC.load(path)
    for p, q in zip(model.predict_proba(demos), again.predict_proba(demos), strict=True):
        np.testing.assert_allclose(p, q)
    np.testing.assert_array_equal(model.predict(demos), again.predict(demos))
    assert np.isclose(model.score(demos), np.mean(model.log_likelihood(demos)))
    assert again.history_ == model.history_
    for name in ("converged_", "n_iter_", "n_features_in_", "loss_"):
        assert getattr(again, name) == getattr(model, name), name
    # User-defined value features cannot be saved: load needs them again.
    fn = FunctionValueFeatures(lambda d: np.zeros((d.n_actions, 1)), 1)
    custom = GibbsIOC(value_features=fn, max_iter=3).fit(demos)
    p2 = custom.save(tmp_path / "custom.npz")
    with pytest.raises(InvalidParameterError, match="pass them again"):
        GibbsIOC.load(p2)
    assert GibbsIOC.load(p2, value_features=fn).value_features is fn


def _underflow_instance(chosen: int = 1) -> DecisionSet:
    """Star 0 -> 1 (goal) cheap, 0 -> 2 -> 1 costly; by default the costly action is taken."""
    g = hioc.Graph.from_edges(3, [0, 0, 2], [1, 2, 1], [[1.0], [1.0], [800.0]])
    actions = (g.edge_ids([0], [1]), g.edge_ids([0], [2]))
    return DecisionSet([[Decision(g, goal=1, node=0, actions=actions, chosen=chosen)]])


def test_log_likelihood_in_log_space_where_the_probability_underflows():
    data = _underflow_instance()
    w = np.array([1.0])
    # By hand: E = (1, 1 + 800) so log p(chosen) = -801 - log(e^-1 + e^-801) = -800 - log1p(e^-800).
    expected = -800.0 - np.log1p(np.exp(-800.0))
    # Fitted on the cheap choice, the weight only grows (w >= 1), so p(costly) underflows.
    model = GibbsIOC(max_iter=1).fit(_underflow_instance(chosen=0))
    assert model.weights_[0] >= 1.0
    ll = model.log_likelihood(data)
    assert np.all(np.isfinite(ll)), ll
    np.testing.assert_allclose(ll.sum(), -gibbs_nll(data, model.weights_)[0], rtol=1e-12)
    assert np.isclose(model.score(data), ll.mean())
    assert gibbs_policy(data, w)[0][1] == 0.0  # the probability itself underflows
    np.testing.assert_allclose(gibbs_policy(data, w, log=True)[0], [0.0, expected], atol=1e-12)


@SETTINGS
@given(seeds)
def test_log_policy_is_the_log_of_the_policy(seed):
    _graph, demos, rng = _instance(seed)
    data = DecisionSet(demos, VALUE_FEATURES)
    w = _weights(data, rng)
    for p, log_p in zip(gibbs_policy(data, w), gibbs_policy(data, w, log=True), strict=True):
        np.testing.assert_allclose(np.exp(log_p), p, rtol=1e-12)


# ------------------------------------------------------------------------------------- bad input
def _line_graph():
    # 0 -> 1 -> 2 (goal), 0 -> 3 (a sink that cannot reach the goal)
    return hioc.Graph.from_edges(4, [0, 1, 0], [1, 2, 3], np.ones((3, 1)))


def test_empty_action_set():
    g = _line_graph()
    with pytest.raises(InvalidDemonstrationError, match="action set at node 0 is empty"):
        Decision(g, 2, 0, (), 0)
    with pytest.raises(InvalidDemonstrationError, match="action set is empty"):
        Decision.from_node_paths(g, 2, [], [0, 1])


def test_demonstrated_action_not_in_action_set():
    g = _line_graph()
    e01 = int(g.edge_ids([0], [1])[0])
    with pytest.raises(
        InvalidDemonstrationError, match=r"index 3 at node 0 is not in the action set"
    ):
        Decision(g, 2, 0, (e01,), 3)
    with pytest.raises(InvalidDemonstrationError, match=r"\[0, 3\] is not in the action set"):
        Decision.from_node_paths(g, 2, [[0, 1]], [0, 3])
    with pytest.raises(InvalidDemonstrationError, match="not in the action set"):
        decisions_from_path(g, [0, 2])


def test_bad_actions():
    g = _line_graph()
    e12 = int(g.edge_ids([1], [2])[0])
    with pytest.raises(InvalidDemonstrationError, match="not from the current node 0"):
        Decision(g, 2, 0, (e12,), 0)
    with pytest.raises(InvalidDemonstrationError, match="edge id outside"):
        Decision(g, 2, 0, (99,), 0)
    with pytest.raises(InvalidDemonstrationError, match="nothing to decide"):
        Decision(g, 2, 2, (e12,), 0)
    with pytest.raises(InvalidDemonstrationError, match="ending with the current node"):
        Decision(g, 2, 1, (e12,), 0, history=np.array([0]))


def test_actions_through_the_goal_are_refused():
    """The goal is absorbing: an action may end at it but not go on past it."""
    # 0 -> 1 (goal) -> 2 -> 1, and 0 -> 2.
    g = hioc.Graph.from_edges(3, [0, 1, 2, 0], [1, 2, 1, 2], np.ones((4, 1)))
    through = g.edge_ids([0, 1], [1, 2])  # 0 -> 1 -> 2 passes the goal 1
    ends_at = g.edge_ids([0, 2], [2, 1])  # 0 -> 2 -> 1 ends at it
    with pytest.raises(InvalidDemonstrationError, match="passes through the goal 1 before its end"):
        Decision(g, 1, 0, (ends_at, through), 0)
    with pytest.raises(InvalidDemonstrationError, match="passes through the goal 1"):
        Decision.from_node_paths(g, 1, [[0, 2, 1], [0, 1, 2]], 0)
    dec = Decision(g, 1, 0, (ends_at, g.edge_ids([0], [1])), 1)
    assert dec.ends.tolist() == [1, 1]


def test_goal_unreachable_from_an_explicit_action_end():
    g = _line_graph()
    actions = (g.edge_ids([0], [1]), g.edge_ids([0], [3]))
    with pytest.raises(
        NoPathError, match=r"goal 2 cannot be reached from node 3, where action 1 .* at node 0"
    ):
        DecisionSet([[Decision(g, 2, 0, actions, 0)]])
    with pytest.raises(NoPathError, match="cannot be reached from node 3"):
        optimal_feature_counts(g, np.ones(3), 2, [int(g.edge_ids([0], [3])[0])])


def test_demonstrations_on_graphs_with_dead_ends_drop_the_dead_end_actions():
    """A one-way cul-de-sac has J = inf (probability 0): from a path it is not an action."""
    g = _line_graph()  # 0 -> 3 is a dead end
    decs = decisions_from_path(g, [0, 1, 2])
    assert [d.n_actions for d in decs] == [1, 1]
    assert g.heads[decs[0].actions[decs[0].chosen][0]] == 1
    # The same model as on the graph without the dead end (an independent reference).
    clean = hioc.Graph.from_edges(3, [0, 1], [1, 2], np.ones((2, 1)))
    w = np.array([1.3])
    ref = DecisionSet([hioc.Demonstration(clean, np.array([0, 1, 2]))])
    data = DecisionSet([hioc.Demonstration(g, np.array([0, 1, 2]))])
    assert gibbs_nll(data, w)[0] == pytest.approx(gibbs_nll(ref, w)[0])
    model = GibbsIOC(max_iter=3).fit([hioc.Demonstration(g, np.array([0, 1, 2]))])
    np.testing.assert_allclose(model.decision_log_likelihood(data), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(model.log_likelihood(data), [0.0], atol=1e-12)
    # A dead end beside a real choice: the choice keeps its two actions, the dead end goes.
    g2 = hioc.Graph.from_edges(5, [0, 0, 0, 1, 4], [1, 3, 4, 2, 2], np.ones((5, 1)))
    (d0, _) = decisions_from_path(g2, [0, 4, 2])
    assert sorted(int(g2.heads[a[0]]) for a in d0.actions) == [1, 4]
    assert int(g2.heads[d0.actions[d0.chosen][0]]) == 4
    # Only when the demonstrated step itself cannot reach the goal is it an error.
    with pytest.raises(NoPathError, match=r"goal 2 cannot be reached from node 3.*path step 0"):
        decisions_from_path(g, [0, 3], goal=2)


@pytest.mark.parametrize(
    ("fn", "match"),
    [
        (lambda d: np.zeros((d.n_actions, 2)), r"have shape \(\d+, 2\); expected"),
        (lambda d: np.zeros(d.n_actions), r"have shape \(\d+,\); expected"),
        (lambda d: np.full((d.n_actions, 1), np.nan), "non-finite"),
        (lambda d: np.full((d.n_actions, 1), np.inf), "non-finite"),
    ],
)
def test_bad_value_features(fn, match):
    _, demos, _ = _instance(1)
    with pytest.raises(InvalidParameterError, match=match):
        DecisionSet(demos, FunctionValueFeatures(fn, 1))


def test_surrogates_need_chains_and_weights_need_shape():
    graph, demos, _ = _instance(4)
    decs = decisions_from_path(graph, demos[0].nodes)
    broken = DecisionSet([decs[:1] + decs[2:]])  # a gap
    single = DecisionSet(decs[:1])  # ends before the goal
    w = np.ones(graph.n_features)
    for data in (broken, single):
        for fun in (perceptron_loss, expert_augmentation_loss, soft_backup_loss):
            with pytest.raises(InvalidDemonstrationError, match="chain of decisions"):
                fun(data, w)
        gibbs_nll(data, w)  # the NLL treats decisions independently
    with pytest.raises(InvalidParameterError, match=r"w must be a finite array of shape \(3,\)"):
        gibbs_nll(single, np.ones(4))
    with pytest.raises(InvalidParameterError, match="non-finite"):
        gibbs_nll(single, np.array([1.0, np.nan, 1.0]))
    with pytest.raises(InvalidDemonstrationError, match="no demonstrations"):
        DecisionSet([])
    with pytest.raises(InvalidDemonstrationError, match="trajectory 0 is a str"):
        DecisionSet(["abc"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"l2": -1}, r"The 'l2' parameter of GibbsIOC must be a float in \[0.0, inf\). Got -1"),
        ({"optimizer": "sgd"}, "The 'optimizer' parameter of GibbsIOC must be one of"),
        ({"surrogate_init": "magic"}, "The 'surrogate_init' parameter of GibbsIOC must be one of"),
        ({"max_iter": 1.5}, "The 'max_iter' parameter of GibbsIOC must be an int"),
        ({"step": 0}, "The 'step' parameter of GibbsIOC must be a float in"),
        ({"value_features": "x"}, "The 'value_features' parameter of GibbsIOC"),
    ],
)
def test_hyperparameters_validated_at_fit(kwargs, match):
    _, demos, _ = _instance(0)
    model = GibbsIOC(**kwargs)  # __init__ only stores
    with pytest.raises(InvalidParameterError, match=match):
        model.fit(demos)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_iter": 0},
        {"max_iter": -3},
        {"tol": 0.0},
        {"tol": -1e-3},
        {"tol": float("nan")},
        {"l2": -1.0},
        {"step": 0.0},
        {"optimizer": "adam"},
    ],
)
def test_shared_hyperparameters_validated_like_maxent(kwargs):
    """max_iter >= 1, tol in (0, inf), ...: the same check and message as hioc.MaxEntIOC."""
    _, demos, _ = _instance(0)
    with pytest.raises(InvalidParameterError) as ref:
        hioc.MaxEntIOC(progress=False, **kwargs).fit(demos)
    expected = str(ref.value).replace("MaxEntIOC", "GibbsIOC")
    if "optimizer" in kwargs:  # the same choices, listed in each estimator's default-first order
        expected = expected.replace("'lbfgs', 'eg'", "'eg', 'lbfgs'")
    with pytest.raises(InvalidParameterError) as err:
        GibbsIOC(**kwargs).fit(demos)
    assert str(err.value) == expected


def test_fitted_attributes_like_maxent():
    _graph, demos, _ = _instance(3)
    for kwargs in ({"max_iter": 1}, {"max_iter": 30}, {"value_features": VALUE_FEATURES}):
        model = GibbsIOC(**kwargs).fit(demos)
        stages = model.stage_results_.values()
        assert model.history_[0]["iteration"] == 0
        assert model.n_iter_ == sum(len(r.history) - 1 for r in stages)
        assert model.converged_ == all(r.converged for r in stages)
        assert model.n_features_in_ == model.weights_.size == model.n_value_features_ + 3
    assert GibbsIOC(max_iter=1).fit(demos).n_iter_ == 1  # one stage, one step
    assert not GibbsIOC(max_iter=1).fit(demos).converged_
    assert GibbsIOC(max_iter=500, tol=1e-3).fit(demos).converged_


def test_load_refuses_files_of_the_old_layout(tmp_path):
    """Files of the first layout (kind "GibbsIOC", or a summed loss with `cost_init`) are refused."""
    from hioc._io import load_model, save_model

    _, demos, _ = _instance(2)
    model = GibbsIOC(max_iter=5).fit(demos)
    path = model.save(tmp_path / "new.npz")
    header, arrays = load_model(path, "hioc.GibbsIOC")
    params = dict(header["params"])
    params["cost_init"] = params.pop("init")
    extra = {k: v for k, v in header["extra"].items() if k != "gibbs_format"}
    for kind in ("hioc.GibbsIOC", "GibbsIOC"):
        old = save_model(tmp_path / "old.npz", kind, params, arrays, extra)
        with pytest.raises(HiocError, match="older layout|holds a 'GibbsIOC' model"):
            GibbsIOC.load(old)
    again = GibbsIOC.load(path)
    np.testing.assert_array_equal(again.weights_, model.weights_)
    assert again.n_iter_ == model.n_iter_ and again.n_features_in_ == model.n_features_in_
    with pytest.raises(HiocError, match="holds a 'hioc.GibbsIOC' model, not a 'hioc.MaxEntIOC'"):
        hioc.MaxEntIOC.load(path)


def test_negative_cost_features_and_not_fitted(tmp_path):
    graph = hioc.Graph.from_edges(3, [0, 1], [1, 2], np.array([[1.0], [-0.5]]))
    with pytest.raises(InvalidParameterError, match="cost features must be non-negative"):
        GibbsIOC().fit([hioc.Demonstration(graph, np.array([0, 1, 2]))])
    with pytest.raises(NotFittedError, match="not fitted yet"):
        GibbsIOC().predict_proba([])
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    with pytest.raises(HiocError, match="is not a saved hioc model"):
        GibbsIOC.load(bad)
    with pytest.raises(InvalidParameterError, match="no saved model"):
        GibbsIOC.load(tmp_path / "missing.npz")


# ------------------------------------------------------------------------------------- the docs
def test_docs_example_runs():
    text = (Path(__file__).resolve().parents[1] / "docs" / "gibbs.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "docs/gibbs.md has no python example"
    for block in blocks:
        exec(compile(block, "docs/gibbs.md", "exec"), {})


# ------------------------------------------------------------------------- callback and sampling
def test_callback_sees_every_record_of_every_stage_and_can_stop():
    _, demos, _ = _instance(5, n_trips=4)
    seen = []
    model = GibbsIOC(value_features=VALUE_FEATURES, max_iter=8).fit(
        demos, callback=lambda est, rec: seen.append((rec["stage"], est.weights_.copy())) and None
    )
    assert [s for s, _ in seen] == [h["stage"] for h in model.history_]
    assert {"stage1", "stage2", "stage3"} == {s for s, _ in seen}
    assert np.all(seen[0][1][: VALUE_FEATURES.n_features] == 0)  # stage 1: w_v = 0
    np.testing.assert_allclose(seen[-1][1], model.weights_)

    def stop(est, rec):
        return rec["stage"] == "stage2" and rec["iteration"] == 2

    stopped = GibbsIOC(value_features=VALUE_FEATURES, max_iter=8).fit(demos, callback=stop)
    assert stopped.history_[-1]["stage"] == "stage2" and stopped.history_[-1]["iteration"] == 2
    assert not stopped.converged_ and "stage3" not in stopped.stage_results_
    data = DecisionSet(demos, VALUE_FEATURES)
    assert stopped.loss_ == pytest.approx(gibbs_nll(data, stopped.weights_)[0] / len(demos))


@pytest.mark.parametrize("with_values", [False, True])
def test_sampled_paths_follow_the_fitted_policy(with_values):
    """Path frequencies of 4,000 samples = the product of the policy's p(a | o) along each path.

    With value features the policy reads the walk so far, so this checks that sampling feeds each
    walk's own history to them (the likelihood of a path is computed independently, from the path).
    """
    g = hioc.Graph.from_grid((3, 3), np.random.default_rng(0).uniform(0.2, 1, (3, 3, 2)))
    demos = [hioc.Demonstration(g, np.array(p)) for p in ([0, 1, 2, 5, 8], [0, 3, 4, 7, 8])]
    vf = StackedValueFeatures(RevisitedIntersection(), AngleHistory(1)) if with_values else None
    model = GibbsIOC(value_features=vf, max_iter=5).fit(demos)
    if with_values:
        model.value_weights_[:] = [1.5, -0.3]  # make the history matter (a view of weights_)
    walks = model.sample(g, 0, 8, 4000, np.random.default_rng(1))
    assert all(w[0] == 0 and w[-1] == 8 and np.all(w[:-1] != 8) for w in walks)
    counts: dict[tuple, int] = {}
    for w in walks:
        counts[tuple(w.tolist())] = counts.get(tuple(w.tolist()), 0) + 1
    top = sorted(counts, key=counts.get, reverse=True)[:6]
    p = np.exp(model.log_likelihood([hioc.Demonstration(g, np.array(t)) for t in top]))
    freq = np.array([counts[t] for t in top]) / len(walks)
    sigma = np.sqrt(p * (1 - p) / len(walks))
    assert np.all(np.abs(freq - p) <= 4.5 * sigma + 1e-3), (freq, p)
    a, b = (model.sample(g, 0, 8, 30, np.random.default_rng(7)) for _ in range(2))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))  # seeded
    with pytest.raises(InvalidParameterError, match="rng must be a numpy.random.Generator"):
        model.sample(g, 0, 8, 2, 0)
    with pytest.raises(NotFittedError):
        GibbsIOC().sample(g, 0, 8, 1, np.random.default_rng(0))
