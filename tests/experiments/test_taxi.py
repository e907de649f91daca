"""The taxi turn-prediction experiment: metrics by hand, the Markov model, and the quick run."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from hioc.errors import InvalidParameterError
from hioc.experiments import taxi
from hioc.graph import Graph


def test_turn_metrics_by_hand():
    probs = [np.array([0.5, 0.5]), np.array([0.7, 0.2, 0.1]), np.array([0.1, 0.9])]
    chosen = np.array([0, 1, 1])
    acc, logp = taxi.turn_metrics(probs, chosen)
    # A tie between two options earns half a hit; a miss nothing; a hit one.
    assert acc == pytest.approx((0.5 + 0.0 + 1.0) / 3)
    assert logp == pytest.approx((math.log(0.5) + math.log(0.2) + math.log(0.9)) / 3)


def test_uniform_guess_scores_its_expected_accuracy():
    rng = np.random.default_rng(0)
    sizes = rng.integers(2, 5, size=200)
    probs = [np.full(n, 1.0 / n) for n in sizes]
    chosen = np.array([rng.integers(n) for n in sizes])
    acc, logp = taxi.turn_metrics(probs, chosen)
    assert acc == pytest.approx(np.mean(1.0 / sizes))
    assert logp == pytest.approx(np.mean(-np.log(sizes)))


def test_paired_test_by_hand():
    # IOHC alone right on decisions 1 and 2, Gibbs alone on decision 3: 2 of 3 discordant pairs,
    # two-sided binomial p = P(X <= 1 or X >= 2 | n=3, 1/2) = 1.
    cg, ci = np.array([1.0, 0.0, 0.0, 1.0]), np.array([1.0, 1.0, 1.0, 0.0])
    lg, li = np.log([0.9, 0.4, 0.3, 0.6]), np.log([0.9, 0.6, 0.7, 0.4])
    out = taxi.paired_test(cg, ci, lg, li)
    assert (out["iohc_only"], out["gibbs_only"]) == (2, 1)
    assert out["mcnemar_p"] == pytest.approx(1.0)
    assert out["gibbs_error"] == pytest.approx(0.5) and out["iohc_error"] == pytest.approx(0.25)
    assert out["mean_logp_diff"] == pytest.approx(np.mean(li - lg))
    # Seven discordant pairs all for IOHC: p = 2 / 2**7.
    out = taxi.paired_test(np.zeros(7), np.ones(7), np.zeros(7), np.ones(7))
    assert out["mcnemar_p"] == pytest.approx(2 / 2**7)


def test_turn_metrics_floors_a_zero_probability_and_counts_it():
    probs = [np.array([1.0, 0.0]), np.array([0.25, 0.75])]
    sc = taxi.turn_scores(probs, np.array([1, 1]))
    assert sc.n_floored == 1
    assert sc.log_probability[0] == pytest.approx(math.log(1e-300))
    assert np.all(np.isfinite(sc.log_probability))
    assert taxi.turn_metrics(probs, np.array([1, 1])) == pytest.approx(
        (0.5, (math.log(1e-300) + math.log(0.75)) / 2)
    )
    # Unnormalised weights are normalised per decision: all ones is the uniform guess.
    assert taxi.turn_metrics([np.ones(4)], np.array([2])) == pytest.approx((0.25, math.log(0.25)))


@pytest.mark.parametrize("bad", [[0.0, 0.0], [np.nan, 1.0], [np.inf, 1.0], [-0.5, 1.5]])
def test_turn_metrics_names_the_model_and_decision_of_unusable_probabilities(bad):
    from hioc.errors import HiocError

    probs = [np.array([0.5, 0.5]), np.array(bad)]
    with pytest.raises(HiocError, match=r"Gibbs \(Full\) gives decision 1 the probabilities"):
        taxi.turn_metrics(probs, np.array([0, 0]), model="Gibbs (Full)")


def test_paired_t_test_is_over_trips_by_hand():
    # Log-probability differences 1, 3 (trip 0), 0 (trip 1), 4 (trip 2): per-trip means 2, 0, 4,
    # mean 2, sd 2, t = 2 / (2 / sqrt 3) = sqrt 3 with 2 degrees of freedom. The t distribution
    # with 2 d.o.f. has P(|T| > t) = 1 - t / sqrt(2 + t^2), so p = 1 - sqrt(3 / 5).
    lg = np.zeros(4)
    li = np.array([1.0, 3.0, 0.0, 4.0])
    credit = np.ones(4)
    out = taxi.paired_test(credit, credit, lg, li, trip=np.array([0, 0, 1, 2]))
    assert out["n_trips"] == 3
    assert out["mean_trip_logp_diff"] == pytest.approx(2.0)
    assert out["ttest_p"] == pytest.approx(1 - math.sqrt(3 / 5), rel=1e-9)
    # One trip: no test.
    assert taxi.paired_test(credit, credit, lg, li, trip=np.zeros(4, int))["ttest_p"] is None


def test_sign_test_counts_a_tie_as_partial_credit_like_the_accuracy():
    # Decision 0: IOHC right, Gibbs tied between two (credit 1/2) -> for IOHC. Decision 1: both
    # tied alike -> neither. Decision 2: Gibbs tied, IOHC wrong -> for Gibbs. Decisions 3-5: IOHC.
    cg = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])
    ci = np.array([1.0, 0.5, 0.0, 1.0, 1.0, 1.0])
    out = taxi.paired_test(cg, ci, np.zeros(6), np.zeros(6))
    assert (out["iohc_only"], out["gibbs_only"]) == (4, 1)
    assert out["mcnemar_p"] == pytest.approx(2 * (1 + 5) / 2**5)  # P(X <= 1 or X >= 4 | 5, 1/2)
    assert out["gibbs_error"] == pytest.approx(1 - cg.mean())


def test_turn_metrics_refuses_mismatched_input():
    with pytest.raises(InvalidParameterError, match="same, non-empty set of decisions"):
        taxi.turn_metrics([np.array([1.0])], np.array([0, 0]))


def test_markov_model_by_hand():
    # Node 0 has out-edges to 1 and 2; node 1 to 0. Training moves: 0->1 three times, 0->2 once.
    g = Graph.from_edges(3, [0, 0, 1], [1, 2, 0], np.ones((3, 1)))
    e01, e02, e10 = g.edge_ids([0, 0, 1], [1, 2, 0])
    p = taxi.markov_edge_probabilities(g, np.array([e01, e01, e01, e02]), alpha=0.5)
    assert p[e01] == pytest.approx(3.5 / 5)
    assert p[e02] == pytest.approx(1.5 / 5)
    assert p[e10] == pytest.approx(1.0)  # a single option, never seen: still certain


def test_road_history_features_match_the_generic_value_features():
    from hioc.gibbs import decisions_from_path
    from hioc.value_features import RevisitedIntersection, RevisitedSegment, StackedValueFeatures
    from hioc.worlds.roads import grid_city, simulate_trips

    net = grid_city(8, rng=np.random.default_rng(0))
    trips = simulate_trips(net, 30, rng=np.random.default_rng(1))
    ours = taxi.road_value_features(net)
    generic = StackedValueFeatures(RevisitedSegment(net.road), RevisitedIntersection(net.end))
    n_on = 0
    for trip in trips:
        for dec in decisions_from_path(net.graph, trip.segments):
            a, b = ours(dec), generic(dec)
            np.testing.assert_array_equal(a, b)
            n_on += int(a.sum())
    assert n_on > 0  # U-turns are always candidates, and they revisit the road and a junction


def test_ablation_graphs_drop_exactly_the_turn_features():
    from hioc.worlds.roads import BASIC_FEATURES, grid_city

    net = grid_city(6, rng=np.random.default_rng(0))
    graphs = taxi._without_turn_features(net)
    turn_cols = [i for i, n in enumerate(BASIC_FEATURES) if n.startswith("turn_")]
    other = [i for i in range(len(BASIC_FEATURES)) if i not in turn_cols]
    basic = graphs["Basic"].edge_features
    assert np.all(basic[:, turn_cols] == 0)
    np.testing.assert_array_equal(basic[:, other], net.graph.edge_features[:, other])
    full = graphs["Full"].edge_features.toarray()
    ref = net.full_graph().edge_features.toarray()
    ref[:, turn_cols] = 0.0
    np.testing.assert_array_equal(full, ref)
    assert net.graph.edge_features[:, turn_cols].sum() == net.n_transitions  # original untouched


def test_config_validation():
    with pytest.raises(InvalidParameterError, match="'n_trips' parameter of taxi.Config"):
        taxi.Config(n_trips=0)
    with pytest.raises(InvalidParameterError, match="'test_fraction' parameter"):
        taxi.Config(test_fraction=1.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seed": -1}, "The 'seed' parameter of taxi.Config must be an int in [0, inf). Got -1"),
        ({"seed": 1.5}, "The 'seed' parameter of taxi.Config must be an int"),
        ({"osm": 3}, "The 'osm' parameter of taxi.Config must be a str or PathLike"),
        ({"noise": -0.1}, "The 'noise' parameter of taxi.Config must be a float in [0, inf)"),
        ({"l2": -1.0}, "The 'l2' parameter of taxi.Config must be a float in [0, inf)"),
        (
            {"markov_alpha": 0.0},
            "The 'markov_alpha' parameter of taxi.Config must be a float in (0",
        ),
        ({"table1_city": 2}, "The 'table1_city' parameter of taxi.Config must be 0"),
        ({"table1_city": -1}, "The 'table1_city' parameter of taxi.Config must be an int in [0"),
        ({"test_fraction": 0.0}, "The 'test_fraction' parameter of taxi.Config must be a float"),
        ({"n_trips": 5, "test_fraction": 0.95}, "withholds 5 test trips and leaves 0 for training"),
        ({"n_trips": 5, "test_fraction": 0.05}, "withholds 0 test trips and leaves 5 for training"),
    ],
)
def test_config_validation_names_the_value_and_the_fix(kwargs, message):
    with pytest.raises(InvalidParameterError) as info:
        taxi.Config(**kwargs)
    assert message in str(info.value)


def test_config_accepts_the_edges_of_its_domains(tmp_path):
    taxi.Config(seed=0, noise=0.0, l2=0.0, table1_city=0, osm=str(tmp_path / "a.osm.pbf"))
    taxi.Config(table1_city=3, osm=tmp_path, n_trips=2, test_fraction=0.5)


@pytest.fixture(scope="module")
def pyrosm():
    """The ``roads`` extra; the tests below read .osm.pbf files."""
    return pytest.importorskip("pyrosm")


def test_not_an_osm_file_is_a_clear_error(tmp_path, pyrosm):
    bad = tmp_path / "city.osm.pbf"
    bad.write_bytes(b"\x00\x01 definitely not protobuf")
    with pytest.raises(InvalidParameterError, match="could not read"):
        taxi.run(taxi.Config(osm=bad, n_trips=10), progress=False)


@pytest.fixture(scope="module")
def quick(tmp_path_factory, pyrosm):
    result = taxi.run(taxi.Config.quick(), progress=False)
    out = tmp_path_factory.mktemp("taxi")
    paths = result.write(out)
    return result, out, paths


def test_quick_run_writes_table_json_and_figure(quick):
    _result, out, paths = quick
    assert {p.name for p in paths} == {"results.json", "results.md", "taxi_turns.png"}
    data = json.loads((out / "results.json").read_text())
    models = [r["model"] for r in data["rows"]]
    expected = [
        "Random guess",
        "Markov model",
        "Gibbs (Basic)",
        "IOHC (Basic)",
        "Gibbs (Full)",
        "IOHC (Full)",
        "Oracle",
    ]
    assert [m for m in models if m != "MaxEnt IOC (Full)"] == expected
    for r in data["rows"]:
        assert 0.0 <= r["accuracy"] <= 1.0 and r["log_probability"] <= 0.0
    md = (out / "results.md").read_text()
    assert "Table 2" in md and "88.8%" in md and "Table 1" in md and "315704" in md
    assert (out / "taxi_turns.png").stat().st_size > 10_000


def test_table2_json_is_turn_metrics_of_the_recorded_probabilities(quick):
    result, out, _ = quick
    data = json.loads((out / "results.json").read_text())
    steps = result.test_steps
    rows = [*data["rows"], *data["ablation_rows"]]
    assert {r["model"] for r in rows} == set(result.test_probabilities)
    for r in rows:
        probs = taxi.split_candidates(steps, result.test_probabilities[r["model"]])
        acc, logp = taxi.turn_metrics(probs, steps.chosen)
        assert r["accuracy"] == pytest.approx(acc, abs=1e-12)
        assert r["log_probability"] == pytest.approx(logp, abs=1e-12)
        assert r["n_decisions"] == steps.n_steps and r["n_floored"] >= 0
    assert "Infinity" not in (out / "results.json").read_text()


def test_quick_run_orders_the_models_sensibly(quick):
    result, _, _ = quick
    score = {s.model: s for s in result.scores}
    # Every model sees the same test decisions.
    assert len({s.n_decisions for s in result.scores}) == 1
    # Random guess: exactly its expected accuracy (ties split), i.e. below 1/2 with 2+ options.
    assert score["Random guess"].accuracy < 0.5
    # Learning from trips beats guessing, the destination-aware models beat the Markov model,
    # and nothing beats the simulator's own distribution by a wide margin.
    assert score["Markov model"].accuracy > score["Random guess"].accuracy + 0.2
    for name in ("Gibbs (Basic)", "IOHC (Basic)", "Gibbs (Full)", "IOHC (Full)"):
        assert score[name].accuracy > score["Markov model"].accuracy
        assert score[name].log_probability > score["Markov model"].log_probability
        assert score[name].accuracy <= score["Oracle"].accuracy + 0.02
    # Table 1 on the network used: K = 1 is the number of segments and the counts grow.
    counts = result.table1[0]["counts"]
    assert counts[0] == result.network["segments"] and counts[1] == result.network["transitions"]
    assert all(b > a for a, b in itertools.pairwise(counts))
    # The significance test is paired_test on the recorded per-decision scores, trip by trip.
    steps = result.test_steps
    for feats in ("Basic", "Full"):
        g, i = (
            taxi.turn_scores(
                taxi.split_candidates(steps, result.test_probabilities[f"{m} ({feats})"]),
                steps.chosen,
            )
            for m in ("Gibbs", "IOHC")
        )
        expected = taxi.paired_test(
            g.credit, i.credit, g.log_probability, i.log_probability, steps.trip
        )
        for key, value in expected.items():
            assert result.significance[feats][key] == pytest.approx(value, rel=1e-12), key
        assert result.significance[feats]["n_trips"] == result.data["test_trips"]
        red = (expected["gibbs_error"] - expected["iohc_error"]) / expected["gibbs_error"]
        assert result.error_reduction[feats] == pytest.approx(red)


def test_train_and_test_trips_are_disjoint_and_markov_counts_training_only(quick):
    from hioc.worlds.roads import read_osm, trip_steps

    result, _, _ = quick
    train, test = set(result.train_index.tolist()), set(result.test_index.tolist())
    assert not train & test and train | test == set(range(len(result.trips)))
    assert len(test) == result.data["test_trips"] and len(train) == result.data["train_trips"]
    # The scored decisions are the test trips' decisions.
    assert set(np.unique(result.test_index[result.test_steps.trip]).tolist()) <= test
    net = read_osm(result.config.osm)
    g = net.graph
    steps = result.test_steps

    def markov(indices):
        chosen = trip_steps(net, [result.trips[k].segments for k in sorted(indices)]).chosen_edge
        p = taxi.markov_edge_probabilities(g, chosen, result.config.markov_alpha)
        return p[steps.cand_edge]

    recorded = result.test_probabilities["Markov model"]
    np.testing.assert_allclose(recorded, markov(train), rtol=1e-12)
    assert not np.allclose(recorded, markov(train | test))  # the test trips would change it


def test_any_osm_extract_works(pyrosm):
    # pyrosm's other bundled extract (a different part of Helsinki), read through --osm.
    path = pyrosm.get_data("test_pbf")
    config = taxi.Config(
        osm=path,
        n_trips=80,
        n_destinations=5,
        oracle_samples=10,
        max_iter=5,
        maxent=False,
        table1_city=0,
    )
    result = taxi.run(config, progress=False)
    assert result.network["name"] == "test.osm.pbf"
    assert result.data["test_trips"] == 16 and result.data["test_decisions"] > 0
    assert {s.model for s in result.scores} >= {"Random guess", "IOHC (Full)", "Oracle"}


def test_gibbs_is_fitted_on_its_own_and_every_fit_reports_convergence(quick):
    result, out, _ = quick
    data = json.loads((out / "results.json").read_text())
    rows = {r["model"]: r for r in data["rows"]}
    budget = result.config.max_iter
    for feats in ("Basic", "Full"):
        gibbs, iohc = rows[f"Gibbs ({feats})"], rows[f"IOHC ({feats})"]
        # Gibbs gets the three IOHC stages' total budget in its single stage.
        assert gibbs["max_iter"] == 3 * budget and iohc["max_iter"] == budget
        for r in (gibbs, iohc):
            assert isinstance(r["converged"], bool) and 1 <= r["n_iter"] <= 3 * budget
        # A single-stage fit that did not converge used its whole budget.
        assert gibbs["converged"] or gibbs["n_iter"] == 3 * budget
    for name in ("Random guess", "Markov model", "Oracle"):
        assert rows[name]["converged"] is None and rows[name]["n_iter"] is None
    md = (out / "results.md").read_text()
    stopped = [r["model"] for r in data["rows"] if r["converged"] is False]
    for name in stopped:
        assert f"WARNING: {name} stopped at its iteration limit" in md
    assert md.count("WARNING:") == len(stopped)
