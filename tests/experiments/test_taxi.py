"""The taxi turn-prediction experiment: its steps, its report's rules, and the quick run."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from hioc.baselines import markov_edge_probabilities
from hioc.errors import InvalidParameterError
from hioc.experiments import taxi, taxi_report
from hioc.metrics import choice_metrics, choice_scores, paired_comparison


def test_road_value_features_match_a_per_decision_reference():
    """The vectorised Sec. 5.2 features on every step of 30 trips equal a plain set lookup."""
    from hioc.worlds.roads import grid_city, simulate_trips, trip_steps

    net = grid_city(8, rng=np.random.default_rng(0))
    trips = simulate_trips(net, 30, rng=np.random.default_rng(1))
    steps = trip_steps(net, [t.segments for t in trips])
    f = taxi.road_value_features(net).transform(steps)
    expected = []
    for t, trip in enumerate(trips):
        segs = trip.segments
        for i in np.flatnonzero(steps.trajectory == t):
            hist = segs[: int(steps.history_stop[i] - steps.history_start[i])]
            driven, met = set(net.road[hist].tolist()), set(net.end[hist].tolist())
            ends = net.graph.heads[steps.edges[steps.offsets[i] : steps.offsets[i + 1]]]
            expected += [[net.road[e] in driven, net.end[e] in met] for e in ends.tolist()]
    np.testing.assert_array_equal(f, np.array(expected, dtype=float))
    assert f.sum() > 0  # U-turns are always candidates, and they revisit the road and a junction


def test_ablation_graphs_drop_exactly_the_turn_features():
    from hioc.worlds.roads import BASIC_FEATURES, grid_city

    net = grid_city(6, rng=np.random.default_rng(0))
    graphs = taxi.without_turn_features(net)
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
def quick(pyrosm, quick_written):
    return quick_written("reproduce", "taxi")  # the run and files tests/test_runs.py checks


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
        acc, logp = choice_metrics(probs, steps.chosen)
        assert r["accuracy"] == pytest.approx(acc, abs=1e-12)
        assert r["log_probability"] == pytest.approx(logp, abs=1e-12)
        assert r["n_decisions"] == steps.n_decisions and r["n_floored"] >= 0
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
    # The significance test is paired_comparison on the recorded per-decision scores, by trip.
    steps = result.test_steps
    names = {"gibbs_error": "a_error", "iohc_error": "b_error", "iohc_only": "b_only",
             "gibbs_only": "a_only", "mcnemar_p": "sign_test_p", "mean_logp_diff": "mean_logp_diff",
             "mean_trip_logp_diff": "mean_group_logp_diff", "n_trips": "n_groups",
             "ttest_p": "ttest_p"}  # fmt: skip
    for feats in ("Basic", "Full"):
        g, i = (
            choice_scores(
                taxi.split_candidates(steps, result.test_probabilities[f"{m} ({feats})"]),
                steps.chosen,
            )
            for m in ("Gibbs", "IOHC")
        )
        expected = paired_comparison(
            g.credit, i.credit, g.log_probability, i.log_probability, steps.trajectory
        )
        for ours, key in names.items():
            assert result.significance[feats][ours] == pytest.approx(expected[key], rel=1e-12), key
        assert result.significance[feats]["n_trips"] == result.data["test_trips"]
        red = (expected["a_error"] - expected["b_error"]) / expected["a_error"]
        assert result.error_reduction[feats] == pytest.approx(red)


def test_train_and_test_trips_are_disjoint_and_markov_counts_training_only(quick):
    from hioc.worlds.roads import read_osm, trip_steps

    result, _, _ = quick
    train, test = set(result.train_index.tolist()), set(result.test_index.tolist())
    assert not train & test and train | test == set(range(len(result.trips)))
    assert len(test) == result.data["test_trips"] and len(train) == result.data["train_trips"]
    # The scored decisions are the test trips' decisions.
    assert set(np.unique(result.test_index[result.test_steps.trajectory]).tolist()) <= test
    net = read_osm(result.config.osm)
    g = net.graph
    steps = result.test_steps

    def markov(indices):
        chosen = trip_steps(net, [result.trips[k].segments for k in sorted(indices)]).chosen_edge
        p = markov_edge_probabilities(g, chosen, result.config.markov_alpha)
        return p[steps.edges]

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
    stopped = [
        r["model"] for r in [*data["rows"], *data["ablation_rows"]] if r["converged"] is False
    ]
    assert md.count("WARNING:") == (1 if stopped else 0)
    for name in stopped:
        assert f"{name} (" in md.split("WARNING:")[1].splitlines()[0]


def _row(model, converged, max_iter=10):
    return taxi.ModelScore(model, 0.9, -0.1, 5, converged=converged, n_iter=max_iter,
                           max_iter=max_iter)  # fmt: skip


class _Fake:
    """The fields of a taxi Result that the report's rules read."""

    def __init__(self, rows, weights=None, significance=None):
        self.scores, self.ablation_scores = rows, []
        self.weights, self.significance = weights or {}, significance or {}


def test_iteration_limit_note_lists_exactly_the_fits_at_their_limit():
    stages = {"stage1": {"converged": False}, "stage2": {"converged": True},
              "stage3": {"converged": False}}  # fmt: skip
    rows = [_row("Random guess", None), _row("Gibbs (Full)", True, 30), _row("IOHC (Full)", False),
            _row("MaxEnt IOC (Full)", False, 20)]  # fmt: skip
    (note,) = taxi_report.iteration_limit_notes(_Fake(rows, {"Full": {"stages": stages}}))
    assert note.startswith("* WARNING: 2 of the 3 fits stopped at an iteration limit")
    assert "IOHC (Full) (stage1 and stage3, each at its 10-iteration limit)" in note
    assert "MaxEnt IOC (Full) (all 20 iterations)" in note and "Gibbs (Full)" not in note
    # Every fit converged: no warning at all; one fit: the singular.
    assert taxi_report.iteration_limit_notes(_Fake(rows[:2])) == []
    (one,) = taxi_report.iteration_limit_notes(_Fake(rows[:1] + rows[3:]))
    assert "1 of the 1 fits" in one and "its row may be" in one


@pytest.mark.parametrize(
    ("test", "expected"),
    [
        ({"mcnemar_p": 0.2, "ttest_p": 0.5}, "no significant difference in top-1 credit, no "
         "significant difference in log-probability"),
        ({"mcnemar_p": 0.001, "ttest_p": 0.01}, "IOHC better in top-1 credit, IOHC better in "
         "log-probability"),
        ({"mcnemar_p": 0.001, "ttest_p": 0.01, "iohc_only": 1, "gibbs_only": 9,
          "mean_trip_logp_diff": -0.1}, "Gibbs better in top-1 credit, Gibbs better in "
         "log-probability"),
        ({"mcnemar_p": 0.05, "ttest_p": None}, "no significant difference in top-1 credit, no "
         "significant difference in log-probability"),
    ],
)  # fmt: skip
def test_verdicts_follow_from_the_p_values(test, expected):
    full = {"iohc_only": 9, "gibbs_only": 1, "mean_trip_logp_diff": 0.1, **test}
    (line, blank) = taxi_report.verdict_lines(_Fake([], significance={"Basic": full}))
    assert line == f"* Basic: {expected} (each test at the 0.05 level)." and blank == ""


def test_the_oracle_knows_the_remembered_route(quick):
    # At a decision on the driver's remembered route to this destination, the Oracle gives the
    # remembered next segment at least the habit probability (the habitual drivers' share).
    result, _, _ = quick
    cfg, steps, g = result.config, result.test_steps, None
    assert cfg.habit > 0 and cfg.n_drivers > 0
    from hioc.worlds.roads import read_osm

    g = read_osm(cfg.osm).graph
    oracle = taxi.split_candidates(steps, result.test_probabilities["Oracle"])
    test = [result.trips[i] for i in result.test_index]
    checked = 0
    for i, probs in enumerate(oracle):
        trip = test[steps.trajectory[i]]
        assert trip.person >= 0
        here = int(steps.node[i])
        if trip.remembered is None or here not in trip.remembered[:-1]:
            continue
        nxt = trip.remembered[np.flatnonzero(trip.remembered == here)[0] + 1]
        heads = g.heads[steps.edges[steps.offsets[i] : steps.offsets[i + 1]]]
        assert probs[np.flatnonzero(heads == nxt)[0]] >= cfg.habit - 1e-12
        checked += 1
    assert checked > 0
