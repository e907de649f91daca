"""The pedestrian experiment (paper 000, Sec. 5.3): prediction measures and the quick run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.distance import cdist

import hioc
from hioc.experiments import pedestrian_predict as pp
from hioc.value_features import AngleHistory


def test_modified_hausdorff_against_brute_force(rng):
    for _ in range(20):
        a = rng.normal(size=(int(rng.integers(1, 30)), 2))
        b = rng.normal(size=(int(rng.integers(1, 30)), 2))
        d = cdist(a, b)
        expected = max(d.min(axis=1).mean(), d.min(axis=0).mean())
        assert pp.modified_hausdorff(a, b) == pytest.approx(expected)
        assert pp.modified_hausdorff(b, a) == pytest.approx(expected)
    assert pp.modified_hausdorff(a, a) == 0.0


def test_position_along_a_polyline():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(pp.position_along(pts, 0.0), [0, 0])
    np.testing.assert_allclose(pp.position_along(pts, 2.0), [2, 0])
    np.testing.assert_allclose(pp.position_along(pts, 5.0), [3, 2])
    np.testing.assert_allclose(pp.position_along(pts, 99.0), [3, 4])  # clamped to the end


def test_turning_angles_and_their_histogram():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)
    np.testing.assert_allclose(pp.turning_angles(square), np.full(3, np.pi / 2))
    zigzag = np.array([[0, 0], [1, 0], [0, 0], [1, 1], [2, 2]], dtype=float)
    np.testing.assert_allclose(pp.turning_angles(zigzag), [np.pi, np.pi / 4 * 3, 0.0], atol=1e-12)
    hist = pp.angle_histogram(pp.turning_angles(zigzag))
    np.testing.assert_allclose(hist, [1 / 3, 0, 0, 1 / 3, 1 / 3])
    assert hist.sum() == pytest.approx(1.0)


@pytest.fixture(scope="module")
def fitted():
    shape = (6, 7)
    feats = np.ones((*shape, 2))
    feats[..., 1] = np.linspace(0, 1, shape[1])[None, :]
    g = hioc.Graph.from_grid(shape, feats, connectivity=8)
    paths = [
        np.array([0, 8, 16, 24, 32, 40]),
        np.array([1, 9, 17, 25, 33, 40]),
        np.array([7, 15, 23, 31, 39, 40]),
    ]
    demos = [hioc.Demonstration(g, p) for p in paths]
    model = hioc.GibbsIOC(value_features=AngleHistory(2), max_iter=5, progress=False).fit(demos)
    return g, model


def test_continuations_extend_the_prefix_along_edges_and_stop_at_the_goal(fitted, rng):
    g, model = fitted
    prefix = np.array([0, 8])
    walks = pp.continue_walks(model, g, 41, prefix, 6, 50, rng)
    for w in walks:
        np.testing.assert_array_equal(w[:2], prefix)
        assert np.all(g.edge_ids(w[:-1], w[1:]) >= 0)
        assert w[-1] == 41 and np.sum(w == 41) == 1
    short = pp.continue_walks(model, g, 41, prefix, 3, 2, rng)
    assert all(w.size <= prefix.size + 2 for w in short)


def test_first_continuation_step_follows_the_model_policy(fitted):
    # Monte Carlo check of the sampler against predict_proba at one decision with a history.
    g, model = fitted
    prefix = np.array([0, 8, 16])
    node, goal = 16, 41
    out = np.arange(g.indptr[node], g.indptr[node + 1])
    dec = hioc.Decision(g, goal, node, tuple(out.tolist()), 0, prefix)
    p = model.predict_proba([[dec]])[0]
    walks = pp.continue_walks(model, g, goal, prefix, 4000, 1, np.random.default_rng(0))
    heads = g.heads[out]
    freq = np.array([np.mean([w[-1] == h for w in walks]) for h in heads])
    np.testing.assert_allclose(freq, p, atol=4 * np.sqrt(0.25 / 4000))


def _continue_by_predict_proba(model, graph, goal, prefix, n, n_steps, rng):
    """continue_walks as it was: every step's decisions through model.predict_proba."""
    finite = np.isfinite(hioc.cost_to_go(graph, graph.edge_costs(model.cost_weights_), goal).values)
    walks = [list(prefix) for _ in range(n)]
    active = [i for i in range(n) if walks[i][-1] != goal]
    for _ in range(n_steps):
        if not active:
            break
        decisions = []
        for i in active:
            out = np.arange(graph.indptr[walks[i][-1]], graph.indptr[walks[i][-1] + 1])
            out = out[finite[graph.heads[out]]]
            decisions.append(
                [hioc.Decision(graph, goal, walks[i][-1], tuple(out), 0, np.asarray(walks[i]))]
            )
        for i, dec, p in zip(active, decisions, model.predict_proba(decisions), strict=True):
            walks[i].append(
                int(graph.heads[dec[0].actions[int(rng.choice(p.size, p=p / p.sum()))][-1]])
            )
        active = [i for i in active if walks[i][-1] != goal]
    return [np.asarray(w) for w in walks]


@pytest.mark.parametrize("iohc", [True, False])
def test_continuations_equal_the_step_by_step_predict_proba_sampler(fitted, iohc):
    # One search for J and the vectorised value features draw the very same walks.
    g, model = fitted
    if not iohc:
        model = hioc.GibbsIOC(max_iter=5, progress=False).fit(
            [hioc.Demonstration(g, np.array([0, 8, 16, 24, 32, 40]))]
        )
    for seed, prefix in enumerate(([0, 8], [2], [14, 15, 16])):
        args = (model, g, 41, np.array(prefix), 5, 12)
        got = pp.continue_walks(*args, np.random.default_rng(seed))
        want = _continue_by_predict_proba(*args, np.random.default_rng(seed))
        assert [w.tolist() for w in got] == [w.tolist() for w in want]


@pytest.fixture(scope="module")
def quick(quick_run):
    pytest.importorskip("jupedsim")
    return quick_run("reproduce", "pedestrian")


def test_iohc_stage1_is_the_gibbs_fit(quick):
    # Stage 1 of IOHC is the Gibbs model (w_v = 0) from the same start with the same optimiser.
    for r in quick.main:
        g, i = r["curves"]["Gibbs"], r["curves"]["IOHC"]
        n1 = sum(s == "stage1" for s in i["stage"])
        np.testing.assert_allclose(i["val"][:n1], g["val"][:n1], rtol=1e-12)
        np.testing.assert_allclose(i["train"][:n1], g["train"][:n1], rtol=1e-12)


def test_quick_run_summary_agrees_with_its_seeds(quick):
    s = quick.summary["main"]
    for m in ("Gibbs", "IOHC"):
        vals = [r["val_nll"][m] for r in quick.main]
        assert s["val_nll"][m]["mean"] == pytest.approx(np.mean(vals))
        assert s["val_nll"][m]["low"] <= s["val_nll"][m]["mean"] <= s["val_nll"][m]["high"]
        for r in quick.main:
            assert r["val_nll"][m] == r["curves"][m]["val"][-1]
    ranking = s["ranking"]
    md = quick.to_markdown()
    expected = {"yes": "the claim holds", "tie": "tie by the rule", "no": "the claim FAILS"}
    assert expected[ranking["iohc_outcome"]] in md


def test_quick_run_writes_json_markdown_and_figures(quick, quick_written):
    _, out, paths = quick_written("reproduce", "pedestrian")  # shared with tests/test_runs.py
    names = sorted(p.name for p in paths)
    assert names == sorted(
        [
            "results.json",
            "results.md",
            "fig4_validation_nll.png",
            "sampled_vs_real.png",
            "prediction.png",
        ]
    )
    data = json.loads((out / "results.json").read_text())
    assert (data["config"]["n_train"], data["config"]["n_val"]) == (10, 8)  # Config.quick()
    assert len(quick.main[0]["tracks"]) == quick.config.n_train + quick.config.n_val
    pred = data["summary"]["prediction"]
    for m in ("Gibbs", "IOHC"):
        assert 0.0 <= pred[m]["angle_tv"]["mean"] <= 1.0
        assert pred[m]["mhd"]["mean"] > 0.0
