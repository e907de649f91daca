"""The office world (floor plans, grid, Sec. 5.3 features), JuPedSim walkers and track projection."""

from __future__ import annotations

import sys

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

import hioc  # noqa: E402
from hioc.errors import HiocError, InvalidDemonstrationError, InvalidParameterError  # noqa: E402
from hioc.worlds.office import (  # noqa: E402
    LAYOUTS,
    OfficeLayout,
    SimulationError,
    office_layout,
    office_world,
    project_track,
    simulate_walkers,
)


def _box(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def small_layout():
    return OfficeLayout(
        "small",
        _box(0, 0, 3, 2),
        {"desk": _box(1.0, 0.6, 2.0, 1.2)},
        doors={"door": (0.2, 1.8)},
        desks={"seat": (1.5, 0.35)},
    )


@pytest.fixture(scope="module")
def world():
    return office_world(small_layout(), cell=0.15)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_builtin_layouts_build_with_every_goal_free(name):
    w = office_world(name)
    assert set(w.goal_nodes) == set(w.layout.goals)
    for node in w.goal_nodes.values():
        assert not w.blocked.ravel()[node]
        assert w.graph.out_degree[node] > 0


def test_free_cells_are_the_cells_whose_centre_is_on_the_free_floor(world):
    free_floor = world.layout.walkable()
    h, wd = world.shape
    for r in range(h):
        for c in range(wd):
            centre = shapely.Point(
                world.origin[0] + (c + 0.5) * 0.15, world.origin[1] + (r + 0.5) * 0.15
            )
            on_floor = free_floor.contains(centre) and not any(
                o.intersects(centre) for o in world.layout.objects.values()
            )
            assert (not world.blocked[r, c]) == on_floor, (r, c)


def test_graph_is_the_8_neighbourhood_of_the_free_cells(world):
    h, wd = world.shape
    free = ~world.blocked
    expected = set()
    for r in range(h):
        for c in range(wd):
            if not free[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    r2, c2 = r + dr, c + dc
                    if (dr or dc) and 0 <= r2 < h and 0 <= c2 < wd and free[r2, c2]:
                        expected.add((r * wd + c, r2 * wd + c2))
    g = world.graph
    got = set(zip(g.tails.tolist(), g.heads.tolist(), strict=True))
    assert got == expected


def test_blurred_obstacle_features_match_a_direct_convolution(world):
    from scipy.signal import convolve2d

    occupancy = world.blocked.astype(float)
    for j, sigma_m in enumerate((0.15, 0.3, 0.6, 1.2), start=1):
        s = sigma_m / world.cell
        radius = int(4.0 * s + 0.5)  # scipy's default truncation
        x = np.arange(-radius, radius + 1)
        k1 = np.exp(-0.5 * (x / s) ** 2)
        k1 /= k1.sum()
        padded = np.pad(occupancy, radius, constant_values=1.0)
        direct = convolve2d(padded, np.outer(k1, k1), mode="valid")
        np.testing.assert_allclose(world.cell_features[..., j], np.clip(direct, 0, 1), atol=1e-12)
    assert np.all(world.cell_features[..., 0] == 1.0)
    assert world.cell_features.min() >= 0.0 and world.cell_features.max() <= 1.0


def test_presence_feature_marks_free_cells_within_the_radius_of_an_object(world):
    desk = world.layout.objects["desk"]
    h, wd = world.shape
    for r in range(h):
        for c in range(wd):
            p = shapely.Point(
                world.origin[0] + (c + 0.5) * 0.15, world.origin[1] + (r + 0.5) * 0.15
            )
            near = desk.distance(p) <= 0.3 and not world.blocked[r, c]
            assert world.cell_features[r, c, -1] == float(near)


def test_user_layout_errors_name_the_bad_value():
    with pytest.raises(InvalidParameterError, match="'seat'.*inside object 'desk'"):
        OfficeLayout(
            "x",
            _box(0, 0, 3, 2),
            {"desk": _box(1, 0.5, 2, 1.5)},
            doors={"door": (0.2, 1.8)},
            desks={"seat": (1.5, 1.0)},
        )
    with pytest.raises(InvalidParameterError, match="'door'.*outside the outline"):
        OfficeLayout("x", _box(0, 0, 3, 2), {}, doors={"door": (5.0, 1.0), "d2": (1, 1)})
    with pytest.raises(InvalidParameterError, match="at least two goals"):
        OfficeLayout("x", _box(0, 0, 3, 2), {}, doors={"door": (1.0, 1.0)})
    with pytest.raises(InvalidParameterError, match="not a valid polygon"):
        OfficeLayout(
            "x", [(0, 0), (2, 2), (2, 0), (0, 2)], {}, doors={"a": (0.1, 0.1), "b": (1, 1)}
        )
    with pytest.raises(InvalidParameterError, match="unknown office layout 'attic'"):
        office_layout("attic")


def test_a_layout_with_no_free_cell_is_refused():
    # Two objects that cover the room except two goal points smaller than a cell.
    room = shapely.box(0, 0, 3, 2)
    holes = shapely.Point(0.5, 1.0).buffer(0.02).union(shapely.Point(2.5, 1.0).buffer(0.02))
    layout = OfficeLayout(
        "full", room, {"crate": room.difference(holes)}, doors={"a": (0.5, 1.0), "b": (2.5, 1.0)}
    )
    with pytest.raises(InvalidParameterError, match="no free cell"):
        office_world(layout, cell=0.15)


def test_a_goal_in_a_blocked_cell_is_refused():
    layout = OfficeLayout(
        "tight",
        _box(0, 0, 3, 2),
        {"desk": _box(1.0, 0.5, 2.0, 1.5)},
        doors={"door": (0.2, 1.8)},
        desks={"seat": (1.5, 1.52)},
    )
    with pytest.raises(InvalidParameterError, match="goal 'seat'.*blocked cell"):
        office_world(layout, cell=0.2)


def _track(points, speed=1.0, dt=0.05):
    pts = np.asarray(points, dtype=float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    t = np.arange(0, s[-1] / speed, dt)
    xy = np.column_stack([np.interp(t * speed, s, pts[:, 0]), np.interp(t * speed, s, pts[:, 1])])
    return hioc.Trajectory(t, xy, name="synthetic")


def test_projection_is_a_path_of_edges_from_the_first_to_the_last_cell(world):
    tr = _track([(0.2, 1.8), (2.8, 1.8), (2.8, 0.3), (1.5, 0.3)])
    demo, times = project_track(world, tr)
    r, c = world.cells_of(tr.configurations[[0, -1]])
    assert demo.start == r[0] * world.shape[1] + c[0]
    assert demo.goal == r[1] * world.shape[1] + c[1]
    assert np.all(demo.edges >= 0)  # the Demonstration checked every step is an edge
    assert times.shape == demo.nodes.shape and np.all(np.diff(times) >= 0)
    # every cell centre is within a cell diagonal of the track
    dist = shapely.distance(
        shapely.LineString(tr.configurations), shapely.points(world.centres(demo.nodes))
    )
    assert dist.max() <= 0.15 * np.sqrt(2) / 2 + 1e-9


def test_projection_of_a_diagonal_line_steps_diagonally(world):
    tr = _track([(0.1 + 0.0, 0.1), (0.85, 0.85)], speed=0.5)
    demo, _ = project_track(world, tr)
    rc = np.column_stack(np.divmod(demo.nodes, world.shape[1]))
    steps = np.abs(np.diff(rc, axis=0))
    assert np.all(steps == 1)  # no L-shaped staircase of axis moves


def test_a_track_leaving_the_map_is_a_typed_error(world):
    tr = _track([(0.2, 1.0), (4.0, 1.0)])
    with pytest.raises(
        InvalidDemonstrationError, match=r"leaves the map.*t = .* s, position \(3\.0"
    ):
        project_track(world, tr)


def test_a_track_in_one_cell_is_refused(world):
    tr = hioc.Trajectory([0.0, 1.0], [[0.2, 1.8], [0.21, 1.81]])
    with pytest.raises(InvalidDemonstrationError, match="never leaves its first cell"):
        project_track(world, tr)


# ------------------------------------------------------------------------------ JuPedSim walkers
jps = pytest.importorskip("jupedsim")


@pytest.fixture(scope="module")
def walkers():
    w = office_world("open_office")
    tracks, dropped = simulate_walkers(w, 8, np.random.default_rng(3), mean_gap=0.7)
    return w, tracks, dropped


def test_walkers_start_at_their_start_and_end_at_their_goal(walkers):
    w, tracks, dropped = walkers
    assert dropped == 0 and len(tracks) == 8
    goals = w.layout.goals
    for tr in tracks:
        xy = tr.trajectory.configurations
        np.testing.assert_allclose(xy[0], goals[tr.start], atol=1e-9)
        # the exit stage is a 0.5 m square around the goal
        assert np.max(np.abs(xy[-1] - goals[tr.goal])) <= 0.25 + 0.1
        assert tr.start != tr.goal


def test_walkers_stay_on_the_free_floor_and_below_their_desired_speed(walkers):
    w, tracks, _ = walkers
    floor = w.layout.walkable()
    for tr in tracks:
        xy = tr.trajectory.configurations
        assert shapely.distance(floor, shapely.points(xy[:, 0], xy[:, 1])).max() < 1e-6
        # the collision-free speed model moves at most at the desired speed
        v = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(tr.trajectory.times)
        assert v.max() <= tr.desired_speed * (1 + 1e-6)


def test_several_walkers_walk_at_once_and_avoid_each_other(walkers):
    _, tracks, _ = walkers
    spans = [(t.release, t.release + t.trajectory.duration) for t in tracks]
    overlapping = sum(
        a0 < b1 and b0 < a1 for i, (a0, a1) in enumerate(spans) for (b0, b1) in spans[i + 1 :]
    )
    assert overlapping >= 1
    # no two walkers (radius 0.2 m) overlap at any common recorded time
    for i, a in enumerate(tracks):
        for b in tracks[i + 1 :]:
            ta, tb = a.trajectory.times + a.release, b.trajectory.times + b.release
            common = np.intersect1d(np.round(ta, 6), np.round(tb, 6))
            if common.size:
                pa = a.trajectory.at(common - a.release)
                pb = b.trajectory.at(common - b.release)
                assert np.linalg.norm(pa - pb, axis=1).min() > 0.2


def test_simulation_is_reproducible_from_its_seed():
    w = office_world("meeting_room")
    a, _ = simulate_walkers(w, 3, np.random.default_rng(5))
    b, _ = simulate_walkers(w, 3, np.random.default_rng(5))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.trajectory.configurations, y.trajectory.configurations)


def test_a_jupedsim_failure_is_a_hioc_error(monkeypatch):
    w = office_world("meeting_room")

    def broken(self):
        raise RuntimeError("boom from the engine")

    monkeypatch.setattr(jps.Simulation, "iterate", broken)
    with pytest.raises(SimulationError, match="JuPedSim failed at t = .*boom from the engine"):
        simulate_walkers(w, 2, np.random.default_rng(0))
    assert issubclass(SimulationError, HiocError)


def test_missing_jupedsim_is_a_hioc_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "jupedsim", None)
    with pytest.raises(SimulationError, match="pip install"):
        simulate_walkers(office_world("meeting_room"), 2, np.random.default_rng(0))


def test_projected_walkers_are_demonstrations_of_the_grid(walkers):
    w, tracks, _ = walkers
    for tr in tracks:
        demo, _ = project_track(w, tr.trajectory)
        assert demo.graph is w.graph
        assert len(set(demo.nodes[:-1].tolist()) & {demo.goal}) == 0
