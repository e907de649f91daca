"""Signed distances against brute-force sampling of box surfaces; compiled kernel against numpy."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from hioc.worlds.arm import Box, Scene, forward_kinematics, panda, sphere_centers, wam
from hioc.worlds.arm.distance import (
    clearance,
    point_box_distances,
    scene_distances,
    scene_distances_numpy,
    self_distances,
    sphere_box_distances,
)


def _surface_samples(box: Box, spacing: float) -> np.ndarray:
    """Points on the six faces of ``box`` on a grid of at most ``spacing``."""
    h = box.half
    pts = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        g = [np.linspace(-h[a], h[a], int(np.ceil(2 * h[a] / spacing)) + 1) for a in others]
        uu, vv = np.meshgrid(*g, indexing="ij")
        for sign in (-1.0, 1.0):
            local = np.zeros((uu.size, 3))
            local[:, others[0]], local[:, others[1]], local[:, axis] = (
                uu.ravel(),
                vv.ravel(),
                sign * h[axis],
            )
            pts.append(local)
    local = np.concatenate(pts)
    return box.center + local @ box.rotation.T


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_point_box_distance_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    box = Box(rng.uniform(-0.5, 0.5, 3), rng.uniform(0.05, 0.4, 3), rng.uniform(-np.pi, np.pi))
    points = box.center + rng.uniform(-0.5, 0.5, size=(40, 3))
    spacing = 0.004
    surface = _surface_samples(box, spacing)
    brute = np.sqrt(((points[:, None, :] - surface[None]) ** 2).sum(-1)).min(axis=1)
    inside = Delaunay(box.corners()).find_simplex(points) >= 0
    sd = point_box_distances(points, *(a[None] for a in (box.center, box.half, box.rotation)))[:, 0]
    assert np.all((sd < 0) == inside)
    # |sd| is the exact distance to the surface; the samples can only overestimate it
    assert np.all(np.abs(sd) <= brute + 1e-12)
    assert np.all(brute - np.abs(sd) <= spacing)


def test_sphere_box_distance_is_center_distance_minus_radius():
    box = Box(np.zeros(3), np.array([0.2, 0.4, 0.6]))
    centers = np.array([[[0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.4, 0.0]]])
    radii = np.array([0.1, 0.05, 0.01])
    sd = sphere_box_distances(centers, radii, box.center[None], box.half[None], box.rotation[None])
    np.testing.assert_allclose(sd[0, :, 0], [0.4 - 0.1, -0.1 - 0.05, np.hypot(0.2, 0.2) - 0.01])


@pytest.mark.parametrize("arm", [wam(), panda()], ids=["wam", "panda"])
def test_self_distances_match_explicit_loop(arm):
    q = np.random.default_rng(2).uniform(arm.lower, arm.upper, size=(4, 7))
    c = sphere_centers(arm, forward_kinematics(arm, q))
    d = self_distances(arm, c)
    r = arm.sphere_radii
    for k, (i, j) in enumerate(arm.self_pairs):
        assert abs(arm.sphere_groups[i] - arm.sphere_groups[j]) >= 2
        np.testing.assert_allclose(d[:, k], np.linalg.norm(c[:, i] - c[:, j], axis=1) - r[i] - r[j])


@pytest.mark.parametrize("arm", [wam(), panda()], ids=["wam", "panda"])
def test_arms_are_free_of_self_collision_at_rest(arm):
    q = np.stack([np.zeros(7), 0.5 * (arm.lower + arm.upper)])
    q[0] = np.clip(q[0], arm.lower, arm.upper)
    assert self_distances(arm, sphere_centers(arm, forward_kinematics(arm, q))).min() > 0


def _scene(arm, seed: int, n: int = 6) -> Scene:
    rng = np.random.default_rng(seed)
    objects = tuple(
        Box(
            np.array([rng.uniform(0.3, 0.9), rng.uniform(-0.5, 0.5), 0.1]),
            rng.uniform(0.05, 0.3, 3),
            rng.uniform(-np.pi, np.pi),
            electronic=bool(k == 1),
        )
        for k in range(n)
    )
    return Scene(arm, objects, target=2)


@pytest.mark.parametrize("arm", [wam(), panda()], ids=["wam", "panda"])
def test_compiled_kernel_agrees_with_numpy_twin(arm):
    scene = _scene(arm, 4)
    q = np.random.default_rng(5).uniform(arm.lower, arm.upper, size=(400, 7))
    frames = forward_kinematics(arm, q)
    fast, slow = scene_distances(scene, frames), scene_distances_numpy(scene, frames)
    np.testing.assert_allclose(fast, slow, atol=1e-12)
    assert fast[:, 5].any() or fast[:, 6].any()  # some configurations are above objects


def test_a_scene_read_back_from_a_pickle_gives_the_same_distances_on_the_same_compile():
    # A pickled scene's arm arrays come back writable and contiguous (a fresh arm's are read-only
    # views); the kernel gets the same argument types either way, so it is compiled once.
    from hioc.worlds.arm import distance

    scene = _scene(wam(), 6)
    back = pickle.loads(pickle.dumps(scene))
    assert back.arm.sphere_frames.flags.writeable != scene.arm.sphere_frames.flags.writeable
    frames = forward_kinematics(scene.arm, np.random.default_rng(6).uniform(-1, 1, (50, 7)))
    np.testing.assert_array_equal(scene_distances(back, frames), scene_distances(scene, frames))
    assert len(distance._scene_rows.signatures) == 1


def test_scene_distances_see_an_object_in_the_hand():
    arm = wam()
    q = np.zeros(7)
    hand = forward_kinematics(arm, q)[0, -1, :3, 3]
    scene = Scene(
        arm, (Box(hand, np.full(3, 0.05)), Box(np.array([0.6, 0, 0.1]), np.full(3, 0.1))), 1
    )
    geo = scene_distances(scene, forward_kinematics(arm, q))
    assert geo[0, 0] < 0 and geo[0, -1] < 0  # in collision with the (non-target) box 0
    assert clearance(scene, q)[0] == geo[0, -1]
    far = Scene(arm, (Box(np.array([0.6, 0.5, 0.05]), np.full(3, 0.1)),), 0)
    centers = sphere_centers(arm, forward_kinematics(arm, q))
    to_boxes = sphere_box_distances(centers, arm.sphere_radii, *far.box_arrays).min()
    expect = min(self_distances(arm, centers).min(), to_boxes)
    assert clearance(far, q)[0] == pytest.approx(expect, abs=1e-12) and expect > 0


@pytest.mark.parametrize("threads", [2, 3])
def test_scene_distances_on_threads_equal_one_thread(monkeypatch, threads):
    # The kernel runs on chunks of configurations over the threads usable_threads grants; each
    # row is computed alone, so any split gives the same numbers, bit for bit.
    from hioc.planning import kernels

    scene = _scene(wam(), 11)
    frames = forward_kinematics(scene.arm, np.random.default_rng(11).uniform(-2, 2, (1501, 7)))
    monkeypatch.setattr(kernels, "usable_threads", lambda: 1)
    serial = scene_distances(scene, frames)
    monkeypatch.setattr(kernels, "usable_threads", lambda: threads)
    assert scene_distances(scene, frames).tobytes() == serial.tobytes()
