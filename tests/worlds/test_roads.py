"""Road networks: feature extraction on a hand-made network, history counts, simulator, errors."""

from __future__ import annotations

import numpy as np
import pytest

from hioc.errors import (
    InvalidDemonstrationError,
    InvalidGraphError,
    InvalidParameterError,
    NoPathError,
)
from hioc.worlds.roads import (
    BASIC_FEATURES,
    DEFAULT_DRIVERS,
    DriverType,
    RoadNetwork,
    count_history_states,
    grid_city,
    oracle_turn_probabilities,
    perceived_costs,
    route,
    simulate_trips,
    trip_steps,
)
from hioc.worlds.roads.tags import ROAD_CLASSES, parse_lanes, parse_maxspeed, parse_oneway

# A tiny OSM-like network, everything 100 m long, one 4-way junction at node 2:
#
#              4
#              ^  B: primary, oneway=yes (2 -> 4), maxspeed 50, 3 lanes
#              |
#   1 --6--    2 ----- 3       A: residential, two-way, no maxspeed/lanes (30 km/h, 2 lanes)
#              |                  node 6 is a shape point, not a junction
#              v  C: secondary, oneway=-1 along [5, 2], i.e. only 2 -> 5, maxspeed "30 mph"
#              5
#   and a footway 1 -- 4 that cars may not use.
NODES = {
    "id": np.array([1, 2, 3, 4, 5, 6]),
    "x": np.array([0.0, 100.0, 200.0, 100.0, 100.0, 50.0]),
    "y": np.array([0.0, 0.0, 0.0, 100.0, -100.0, 0.0]),
}
WAYS = [
    {"id": 10, "nodes": [1, 6, 2, 3], "highway": "residential"},
    {
        "id": 20,
        "nodes": [2, 4],
        "highway": "primary",
        "oneway": "yes",
        "maxspeed": "50",
        "lanes": "3",
    },
    {"id": 30, "nodes": [5, 2], "highway": "secondary", "oneway": "-1", "maxspeed": "30 mph"},
    {"id": 40, "nodes": [1, 4], "highway": "footway"},
]
COL = {name: i for i, name in enumerate(BASIC_FEATURES)}


@pytest.fixture(scope="module")
def tiny() -> RoadNetwork:
    return RoadNetwork.from_tables(NODES, WAYS, largest_component=False)


def seg(net: RoadNetwork, a: int, b: int) -> int:
    """Directed segment from OSM junction ``a`` to OSM junction ``b``."""
    jid = net.junction_id
    hit = np.flatnonzero((jid[net.start] == a) & (jid[net.end] == b))
    assert hit.size == 1, (a, b)
    return int(hit[0])


def test_tiny_segments_respect_one_way_streets(tiny):
    # A splits at junction 2 (node 6 is merged), so A gives 1-2 and 2-3 in both directions,
    # B only 2 -> 4, C only 2 -> 5: six directed segments, five junctions.
    assert tiny.n_segments == 6
    assert tiny.n_junctions == 5
    pairs = {
        (int(tiny.junction_id[s]), int(tiny.junction_id[e]))
        for s, e in zip(tiny.start, tiny.end, strict=False)
    }
    assert pairs == {(1, 2), (2, 1), (2, 3), (3, 2), (2, 4), (2, 5)}
    np.testing.assert_allclose(tiny.length_m, 100.0)
    assert tiny.segment_polyline(seg(tiny, 1, 2)).shape == (3, 2)  # 1, 6, 2
    np.testing.assert_allclose(tiny.segment_polyline(seg(tiny, 2, 1))[1], [50.0, 0.0])
    assert tiny.reverse[seg(tiny, 1, 2)] == seg(tiny, 2, 1)
    assert tiny.reverse[seg(tiny, 2, 4)] == -1
    assert int(tiny.junction_degree[tiny.end[seg(tiny, 1, 2)]]) == 4


def test_tiny_turn_types_and_features(tiny):
    g = tiny.graph
    a12, a23, a21, a32 = seg(tiny, 1, 2), seg(tiny, 2, 3), seg(tiny, 2, 1), seg(tiny, 3, 2)
    b, c = seg(tiny, 2, 4), seg(tiny, 2, 5)
    assert g.n_edges == 10  # 4 + 4 options at junction 2, one U-turn at each dead end
    turns = {
        (a12, a23): "straight",
        (a12, b): "left",
        (a12, c): "right",
        (a12, a21): "uturn",
        (a32, a21): "straight",
        (a32, b): "right",
        (a32, c): "left",
        (a32, a23): "uturn",
        (a21, a12): "uturn",
        (a23, a32): "uturn",
    }
    for (s, t), kind in turns.items():
        e = int(g.edge_ids([s], [t])[0])
        assert e >= 0
        f = g.edge_features[e]
        assert f[COL[f"turn_{kind}"]] == 1.0
        assert f[[COL[f"turn_{k}"] for k in ("straight", "right", "left", "uturn")]].sum() == 1.0
    f_b = g.edge_features[g.edge_ids([a12], [b])[0]]
    assert f_b[COL["length_km"]] == pytest.approx(0.1)
    assert f_b[COL["time_min"]] == pytest.approx(100 / (50 / 3.6) / 60)  # 50 km/h from the tag
    assert f_b[COL["km_primary"]] == pytest.approx(0.1)
    assert f_b[COL["km_lanes3plus"]] == pytest.approx(0.1)
    f_c = g.edge_features[g.edge_ids([a12], [c])[0]]
    assert f_c[COL["time_min"]] == pytest.approx(100 / (30 * 1.609344 / 3.6) / 60)  # 30 mph
    assert f_c[COL["km_secondary"]] == pytest.approx(0.1)
    # Secondary, one-way, no lanes tag: the class default 2 (both directions) halved -> 1.
    assert f_c[COL["km_lanes1"]] == pytest.approx(0.1)
    f_a = g.edge_features[g.edge_ids([a12], [a23])[0]]
    assert f_a[COL["time_min"]] == pytest.approx(0.2)  # residential default 30 km/h
    assert np.all(g.edge_features >= 0)
    # Decisions: only the two segments entering the 4-way junction.
    assert set(np.flatnonzero(tiny.decision_segments)) == {a12, a32}


def test_lanes_are_counted_per_direction(tiny):
    # A: residential, two-way, untagged: default 2 for both directions -> 1 each way.
    # B: primary, one-way, lanes=3: all 3 in its one direction. C: secondary, one-way, untagged: 1.
    lanes = {(a, b): int(tiny.lanes[seg(tiny, a, b)]) for a, b in [(1, 2), (2, 1), (2, 3), (3, 2)]}
    assert lanes == {(1, 2): 1, (2, 1): 1, (2, 3): 1, (3, 2): 1}
    assert int(tiny.lanes[seg(tiny, 2, 4)]) == 3
    assert int(tiny.lanes[seg(tiny, 2, 5)]) == 1
    # Tagged two-way roads: ceil(total / 2) each way, or the lanes:forward/backward tags.
    ways = [
        {"id": 1, "nodes": [1, 2], "highway": "primary", "lanes": "3"},
        {"id": 2, "nodes": [2, 3], "highway": "primary", "lanes": "4", "lanes:forward": "3"},
        {"id": 3, "nodes": [2, 4], "highway": "primary", "lanes:backward": "2"},
        {"id": 4, "nodes": [2, 5], "highway": "primary", "lanes": "2;3"},  # first value
    ]
    net = RoadNetwork.from_tables(NODES, ways, largest_component=False)
    got = {(a, b): int(net.lanes[seg(net, a, b)]) for a, b in [(1, 2), (2, 1), (2, 3), (3, 2)]}
    assert got == {(1, 2): 2, (2, 1): 2, (2, 3): 3, (3, 2): 1}
    assert int(net.lanes[seg(net, 4, 2)]) == 2 and int(net.lanes[seg(net, 2, 4)]) == 1
    assert int(net.lanes[seg(net, 2, 5)]) == 1 and int(net.lanes[seg(net, 5, 2)]) == 1


def test_both_builders_give_an_untagged_one_way_road_the_same_lanes():
    nodes = {"id": np.array([0, 1]), "x": np.array([0.0, 100.0]), "y": np.array([0.0, 0.0])}
    ways = [{"id": 1, "nodes": [0, 1], "highway": "primary", "oneway": "yes"}]
    a = RoadNetwork.from_tables(nodes, ways, largest_component=False)
    b = RoadNetwork.from_segments(
        junction_xy=np.array([[0.0, 0.0], [100.0, 0.0]]),
        seg_from=[0],
        seg_to=[1],
        oneway=[1],
        road_class=[ROAD_CLASSES.index("primary")],
        largest_component=False,
    )
    assert a.lanes.tolist() == b.lanes.tolist() == [1]  # primary default 2, halved on a one-way
    # Two-way, untagged, through from_segments: ceil(4 / 2) per direction on a motorway-class road.
    c = RoadNetwork.from_segments(
        junction_xy=np.array([[0.0, 0.0], [100.0, 0.0]]),
        seg_from=[0],
        seg_to=[1],
        road_class=[ROAD_CLASSES.index("motorway")],
        largest_component=False,
    )
    assert c.lanes.tolist() == [2, 2]


def test_full_features_add_one_indicator_per_segment(tiny):
    full = tiny.full_graph()
    d = len(BASIC_FEATURES)
    assert full.n_features == d + tiny.n_segments
    dense = full.edge_features.toarray()
    np.testing.assert_array_equal(dense[:, :d], tiny.graph.edge_features)
    np.testing.assert_array_equal(dense[:, d:].argmax(axis=1), tiny.graph.heads)
    assert full.edge_features.nnz <= tiny.graph.n_edges * (d + 1)


def test_history_state_counts_by_hand(tiny):
    # By hand on the map above. K=1: the 6 directed segments 1->2, 2->1, 2->3, 3->2, 2->4, 2->5.
    # K=2: the 10 transitions: 1->2 and 3->2 each go on to 4 options at junction 2 (straight, left,
    # right, U-turn); 2->1 and 2->3 end at dead ends, where only the U-turn goes on; 2->4 and 2->5
    # end where no drivable road leaves (the footway does not count): 4 + 4 + 1 + 1 = 10.
    # K=3: a walk s -> t -> u counts out_degree(t) for each transition s -> t: from 1->2, going on
    # to 2->3 (1 way on) or 2->1 (1) or 2->4 / 2->5 (0) gives 2; the same from 3->2 gives 2; 2->1 ->
    # 1->2 has 4 ways on and 2->3 -> 3->2 has 4: 2 + 2 + 4 + 4 = 12. Without U-turns only the 6
    # straight/left/right moves at junction 2 remain at K=2, and each ends at a dead end or a
    # junction without exits, where only a U-turn (or nothing) follows: 0 at K=3.
    assert count_history_states(tiny, 3) == [6, 10, 12]
    assert count_history_states(tiny, 3, u_turns=False) == [6, 6, 0]


def test_history_counts_match_brute_force_on_a_grid():
    net = grid_city(5, rng=np.random.default_rng(1))
    g = net.graph
    adj = {s: list(g.successors(s)) for s in range(g.n_nodes)}
    walks = [[s] for s in range(g.n_nodes)]
    expected = [len(walks)]
    for _ in range(3):
        walks = [[*w, t] for w in walks for t in adj[w[-1]]]
        expected.append(len(walks))
    assert count_history_states(net, 4) == expected


def test_largest_component_drops_one_way_dead_ends(tiny):
    net = RoadNetwork.from_tables(NODES, WAYS)
    assert net.n_segments == 4  # B and C lead into dead ends and are dropped
    for s in range(net.n_segments):
        assert net.graph.out_degree[s] >= 1


@pytest.mark.parametrize(
    ("tag", "highway", "expected"),
    [
        ("50", "primary", 50.0),
        ("30 mph", "primary", 48.28032),
        ("40;50", "primary", 40.0),
        ("FI:urban", "residential", 30.0),
        (None, "motorway", 100.0),
        ("signals", "tertiary", 40.0),
    ],
)
def test_parse_maxspeed(tag, highway, expected):
    assert parse_maxspeed(tag, highway) == pytest.approx(expected)


def test_parse_lanes_and_oneway():
    assert parse_lanes("2;3", "primary") == 2
    assert parse_lanes(None, "motorway") == 4
    assert parse_oneway("yes") == 1
    assert parse_oneway("-1") == -1
    assert parse_oneway(None) == 0
    assert parse_oneway(None, "primary", "roundabout") == 1
    assert parse_oneway("no", "motorway") == 0


def test_no_drivable_roads_is_a_clear_error():
    with pytest.raises(InvalidGraphError, match="no drivable roads"):
        RoadNetwork.from_tables(NODES, [WAYS[3]])


def test_way_with_unknown_node_is_a_clear_error():
    with pytest.raises(InvalidGraphError, match="way 99 refers to node 7"):
        RoadNetwork.from_tables(NODES, [{"id": 99, "nodes": [1, 7], "highway": "primary"}])


def test_unreachable_destination_is_a_clear_error(tiny):
    driver = DEFAULT_DRIVERS[1]
    costs = perceived_costs(tiny, driver)
    with pytest.raises(NoPathError, match=r"destination segment \d+ cannot be reached from origin"):
        route(tiny, costs, seg(tiny, 2, 4), seg(tiny, 1, 2))


def test_trip_leaving_the_network_is_a_clear_error(tiny):
    with pytest.raises(InvalidDemonstrationError, match="leaves the network: step 1 is segment 99"):
        tiny.check_trip([0, 99])
    a12, a21 = seg(tiny, 1, 2), seg(tiny, 2, 1)
    with pytest.raises(InvalidDemonstrationError, match="leaves the network between steps 0 and 1"):
        tiny.check_trip([a21, a21])  # a21 ends at junction 1, where a21 does not start
    assert tiny.check_trip([a12, a21]).tolist() == [a12, a21]


def test_driver_type_validation():
    with pytest.raises(InvalidParameterError, match="class_factor of driver 'x' must hold 8"):
        DriverType("x", (1.0,), (0.0, 0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def city() -> RoadNetwork:
    return grid_city(12, rng=np.random.default_rng(0))


def test_simulator_never_makes_an_impossible_move(city):
    rng = np.random.default_rng(3)
    trips = simulate_trips(city, 150, rng=rng, destinations=np.arange(0, city.n_segments, 7))
    for trip in trips:
        segs = trip.segments
        city.check_trip(segs)  # every step is an allowed transition
        assert np.all(city.end[segs[:-1]] == city.start[segs[1:]])
        assert np.unique(segs).size == segs.size  # a shortest path never repeats a segment
        assert city.decision_segments[segs[:-1]].sum() >= 2
        assert trip.destination % 7 == 0 and trip.origin != trip.destination
    steps = trip_steps(city, [t.segments for t in trips])
    assert np.all(steps.chosen >= 0) and np.all(steps.chosen < steps.n_actions)
    np.testing.assert_array_equal(
        city.graph.heads[steps.chosen_edge], np.concatenate([t.segments[1:] for t in trips])
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"destinations": np.array([], dtype=int)}, "destinations is empty"),
        ({"destinations": np.array([10**6])}, "destination segment 1000000 is not a segment"),
        ({"destinations": np.array([-1])}, "destinations must be segment ids"),
        (
            {"max_tries": 0},
            "The 'max_tries' parameter of simulate_trips must be an int in [1, inf)",
        ),
        ({"min_decisions": -1}, "The 'min_decisions' parameter of simulate_trips must be an int"),
    ],
)
def test_simulate_trips_validates_its_arguments(city, kwargs, message):
    with pytest.raises(InvalidParameterError) as info:
        simulate_trips(city, 3, rng=np.random.default_rng(0), **kwargs)
    assert message in str(info.value)


@pytest.mark.parametrize("n_samples", [0, -2, 1.5])
def test_oracle_needs_at_least_one_sample(city, n_samples):
    with pytest.raises(
        InvalidParameterError,
        match=r"The 'n_samples' parameter of oracle_turn_probabilities must be an int in \[1, inf\)",
    ):
        oracle_turn_probabilities(
            city, DEFAULT_DRIVERS[0], 5, n_samples=n_samples, rng=np.random.default_rng(0)
        )


def test_oracle_without_noise_is_the_shortest_path(city):
    driver = DriverType("exact", (1.0,) * 8, (0.0, 2.0, 5.0, 40.0), noise=0.0)
    rng = np.random.default_rng(0)
    goal = 5
    p = oracle_turn_probabilities(city, driver, goal, n_samples=3, rng=rng, smoothing=0.0)
    costs = perceived_costs(city, driver)
    g = city.graph
    for origin in (0, 17, 40, 77):
        if origin == goal:
            continue
        path = route(city, costs, origin, goal)
        e = g.edge_ids(path[:-1], path[1:])
        np.testing.assert_allclose(p[e], 1.0)
    sums = np.bincount(g.tails, weights=p, minlength=g.n_nodes)
    reach = np.arange(g.n_nodes) != goal
    np.testing.assert_allclose(sums[reach], 1.0)


def test_oracle_matches_simulated_frequencies(city):
    # The oracle's probability of the first move agrees with the simulator's frequency of it.
    driver = DEFAULT_DRIVERS[1]
    rng = np.random.default_rng(5)
    origin, goal = 3, 60
    p = oracle_turn_probabilities(city, driver, goal, n_samples=2000, rng=rng, smoothing=0.0)
    g = city.graph
    firsts = [route(city, perceived_costs(city, driver, rng), origin, goal)[1] for _ in range(2000)]
    lo, hi = g.indptr[origin], g.indptr[origin + 1]
    freq = np.array([np.mean(np.asarray(firsts) == h) for h in g.heads[lo:hi]])
    np.testing.assert_allclose(p[lo:hi], freq, atol=0.04)


def test_oracle_matches_simulated_frequencies_mid_trip(city):
    # A decision in the middle of the trip: the segment with 3+ options, not the origin, that the
    # simulated routes pass most often while the oracle is unsure of the next move there. Routes
    # through it are a biased sample of noise draws (the trip so far tells a little about the draw,
    # see hioc.worlds.roads.simulate), so the agreement is close, not exact.
    driver = DEFAULT_DRIVERS[1]
    rng = np.random.default_rng(5)
    origin, goal = 3, 60
    p = oracle_turn_probabilities(city, driver, goal, n_samples=2000, rng=rng, smoothing=0.0)
    g = city.graph
    paths = [route(city, perceived_costs(city, driver, rng), origin, goal) for _ in range(2000)]
    visits = np.zeros(g.n_nodes, int)
    for path in paths:
        visits[path[1:-1]] += 1
    unsure = np.array(
        [
            g.out_degree[s] >= 3 and 0.1 < p[g.indptr[s] : g.indptr[s + 1]].max() < 0.9
            for s in range(g.n_nodes)
        ]
    )
    mid = int(np.argmax(np.where(unsure, visits, 0)))
    assert mid != origin and visits[mid] >= 1000
    nxt = np.array([path[np.flatnonzero(path == mid)[0] + 1] for path in paths if mid in path])
    assert np.median([np.flatnonzero(path == mid)[0] for path in paths if mid in path]) >= 2
    lo, hi = g.indptr[mid], g.indptr[mid + 1]
    freq = np.array([np.mean(nxt == h) for h in g.heads[lo:hi]])
    np.testing.assert_allclose(p[lo:hi], freq, atol=0.04)


def test_grid_city_size_and_features():
    net = grid_city(20, rng=np.random.default_rng(2))
    # About 2 * 20 * 19 streets pieces, most two-way: between 1.2 and 2 directed segments per piece.
    assert 1.2 * 2 * 20 * 19 * 0.9 < net.n_segments <= 2 * 2 * 20 * 19
    assert np.all(net.graph.edge_features >= 0)
    assert np.all(np.isfinite(net.graph.edge_features))
