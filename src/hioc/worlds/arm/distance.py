"""Exact signed distances between the arm's spheres and oriented boxes, and between its own spheres.

The signed distance of a point ``p`` to a box with centre ``c``, half extents ``h`` and rotation
``R`` is computed in the box frame, ``u = R^T (p - c)``, ``v = |u| - h``:

    sd(p) = || max(v, 0) || + min(max_i v_i, 0),

which is the Euclidean distance outside and minus the distance to the nearest face inside. A sphere
of radius ``r`` then has signed distance ``sd(centre) - r``: exact, because the offset surface of a
convex body at distance ``r`` is where the sphere first touches it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from hioc._validation import check_points
from hioc.errors import InvalidParameterError
from hioc.planning.kernels import chunks_on_threads
from hioc.worlds.arm.kinematics import (
    MAX_METRES,
    Arm,
    check_arm,
    check_configurations,
    check_frames,
    link_frames,
    sphere_centers,
)
from hioc.worlds.arm.scene import Scene

__all__ = [
    "SCENE_COLUMNS",
    "clearance",
    "point_box_distances",
    "scene_distances",
    "scene_distances_numpy",
    "self_distances",
    "sphere_box_distances",
]


def point_box_distances(
    points: np.ndarray, centers: np.ndarray, halves: np.ndarray, rotations: np.ndarray
) -> np.ndarray:
    """Signed distances from points to every box.

    Parameters
    ----------
    points : array of float, shape (..., 3)
    centers : array of float, shape (K, 3)
    halves : array of float, shape (K, 3)
        Half extents.
    rotations : array of float, shape (K, 3, 3)
        Box-to-world rotations.

    Returns
    -------
    array of float, shape (..., K)
        Negative inside a box.
    """
    points = check_points(points, "points", (..., 3), bound=MAX_METRES)
    centers, halves, rotations = _check_boxes(centers, halves, rotations, "")
    rel = points[..., None, :] - centers  # (..., K, 3)
    local = np.einsum("...ki,kij->...kj", rel, rotations)  # R^T (p - c)
    v = np.abs(local) - halves
    outside = np.sqrt(np.sum(np.maximum(v, 0.0) ** 2, axis=-1))
    inside = np.minimum(v.max(axis=-1), 0.0)
    return outside + inside


def sphere_box_distances(
    centers: np.ndarray,
    radii: np.ndarray,
    box_centers: np.ndarray,
    box_halves: np.ndarray,
    box_rotations: np.ndarray,
) -> np.ndarray:
    """Signed distances from spheres to boxes.

    Parameters
    ----------
    centers : array of float, shape (B, S, 3)
        Sphere centres (e.g. from :func:`~hioc.worlds.arm.kinematics.sphere_centers`).
    radii : array of float, shape (S,)
    box_centers, box_halves : array of float, shape (K, 3)
    box_rotations : array of float, shape (K, 3, 3)

    Returns
    -------
    array of float, shape (B, S, K)
        ``sd(centre) - radius``; negative means the sphere penetrates the box.
    """
    centers = check_points(centers, "centers", (..., "B", "S", 3), bound=MAX_METRES)
    s = centers.shape[-2]
    radii = check_points(radii, "radii", (s,), bound=MAX_METRES)
    box_centers, box_halves, box_rotations = _check_boxes(
        box_centers, box_halves, box_rotations, "box_"
    )
    return point_box_distances(centers, box_centers, box_halves, box_rotations) - radii[:, None]


def _check_boxes(
    centers: object, halves: object, rotations: object, prefix: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box centres (K, 3), half extents (K, 3), >= 0, and rotations (K, 3, 3), all finite."""
    c = check_points(centers, f"{prefix}centers", ("K", 3), bound=MAX_METRES)
    k = c.shape[0]
    h = check_points(halves, f"{prefix}halves", (k, 3), bound=MAX_METRES)
    r = check_points(rotations, f"{prefix}rotations", (k, 3, 3), bound=1.0 + 1e-6)
    if np.any(h < 0):
        raise InvalidParameterError(
            f"{prefix}halves must be non-negative half extents (metres); got {h.min():.4g}."
        )
    return c, h, r


def self_distances(arm: Arm, centers: np.ndarray) -> np.ndarray:
    """Signed distances between the sphere pairs of :attr:`Arm.self_pairs` (non-adjacent links).

    Parameters
    ----------
    arm : Arm
    centers : array of float, shape (B, S, 3)

    Returns
    -------
    array of float, shape (B, P)
        ``|c_i - c_j| - r_i - r_j`` for every pair.
    """
    check_arm(arm, "self_distances")
    centers = check_points(centers, "centers", ("B", arm.n_spheres, 3), bound=MAX_METRES)
    pairs = arm.self_pairs
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.linalg.norm(centers[:, i] - centers[:, j], axis=-1)
    return gap - arm.sphere_radii[i] - arm.sphere_radii[j]


SCENE_COLUMNS = (
    "min_obstacle_distance",
    "ee_target_distance",
    "ee_mean_obstacle_distance",
    "links_mean_obstacle_distance",
    "self_collision_distance",
    "above_electronic",
    "above_other",
    "min_distance",
)
"""Columns of :func:`scene_distances` (see its docstring)."""


def scene_distances(scene: Scene, frames: np.ndarray) -> np.ndarray:
    """Per-configuration distance summaries of an arm in a scene (compiled, on the idle cores).

    Parameters
    ----------
    scene : Scene
    frames : array of float, shape (B, n + 1, 4, 4)
        Output of :func:`~hioc.worlds.arm.kinematics.forward_kinematics`.

    Returns
    -------
    array of float, shape (B, 8)
        Columns :data:`SCENE_COLUMNS`: smallest sphere-obstacle distance (obstacles: table and
        non-target objects); signed distance of the end-effector point to the target box; mean over
        obstacles of the smallest hand-sphere distance; the same for the other moving spheres;
        smallest self-collision distance; end-effector above an electronic object (0/1); above any
        other object (0/1); smallest distance of any sphere to any box or self pair (the collision
        test: negative means in collision).
    """
    if not isinstance(scene, Scene):
        raise InvalidParameterError(f"scene_distances needs a Scene; got {type(scene).__name__}.")
    arm = scene.arm
    frames = check_frames(arm, frames)
    b = frames.shape[0]
    full = np.empty((b, arm.n_joints + 2, 4, 4))
    full[:, 0] = arm.base
    full[:, 1:] = frames
    box_c, box_h, box_r = scene.box_arrays
    out = np.empty((b, len(SCENE_COLUMNS)))
    # The arm's arrays as fresh C-ordered copies: an arm built here has read-only views, one read
    # back from a pickle (a cached scene, a Dask worker's copy) writable contiguous arrays, and
    # numba compiles the kernel once per such combination (3-4 CPU s each).
    chunks_on_threads(
        _scene_rows,
        b,
        np.ascontiguousarray(full),
        np.array(arm.sphere_frames, dtype=np.int64),
        np.array(arm.sphere_centers, order="C"),
        np.array(arm.sphere_radii, order="C"),
        arm.ee_mask,
        (~arm.ee_mask) & (arm.sphere_frames > 0),
        np.ascontiguousarray(arm.self_pairs),
        np.ascontiguousarray(box_c),
        np.ascontiguousarray(box_h),
        np.ascontiguousarray(box_r),
        scene.target + 1,
        scene.electronic_mask,
        out,
    )
    return out


def clearance(scene: Scene, q: object) -> np.ndarray:
    """Smallest signed distance of the arm to the scene and to itself, per configuration.

    Parameters
    ----------
    scene : Scene
    q : array_like, shape (n,) or (B, n)
        Configurations (radians).

    Returns
    -------
    array of float, shape (B,)
        Minimum over every sphere-box pair (table, objects and target) and every self-collision
        pair; negative means in collision.
    """
    if not isinstance(scene, Scene):
        raise InvalidParameterError(f"clearance needs a Scene; got {type(scene).__name__}.")
    arm = scene.arm
    qq = check_configurations(q, arm.n_joints, "q", arm.name)
    return scene_distances(scene, link_frames(arm, qq)[0])[:, -1]


def scene_distances_numpy(scene: Scene, frames: np.ndarray) -> np.ndarray:
    """Plain-numpy twin of :func:`scene_distances` (same output), the reference in tests."""
    arm = scene.arm
    centers = sphere_centers(arm, frames)
    box_c, box_h, box_r = scene.box_arrays
    sd = sphere_box_distances(centers, arm.sphere_radii, box_c, box_h, box_r)  # (B, S, K)
    p = frames[:, -1, :3, 3]
    target = scene.target + 1
    obst = np.ones(box_c.shape[0], dtype=bool)
    obst[target] = False
    ee = arm.ee_mask
    links = (~ee) & (arm.sphere_frames > 0)
    selfd = self_distances(arm, centers).min(axis=1)
    local = np.einsum("bki,kij->bkj", p[:, None, :] - box_c, box_r)
    over = np.all(np.abs(local[..., :2]) <= box_h[:, :2], axis=-1) & (local[..., 2] > box_h[:, 2])
    over[:, 0] = False
    elec = scene.electronic_mask
    return np.stack(
        [
            sd[:, :, obst].min(axis=(1, 2)),
            point_box_distances(p, box_c, box_h, box_r)[:, target],
            sd[:, ee][:, :, obst].min(axis=1).mean(axis=1),
            sd[:, links][:, :, obst].min(axis=1).mean(axis=1),
            selfd,
            np.any(over & elec, axis=1).astype(float),
            np.any(over & ~elec, axis=1).astype(float),
            np.minimum(sd.min(axis=(1, 2)), selfd),
        ],
        axis=1,
    )


@numba.njit(cache=True, inline="always")
def _box_sd(x: float, y: float, z: float, c, h, r) -> float:
    dx, dy, dz = x - c[0], y - c[1], z - c[2]
    u0 = abs(dx * r[0, 0] + dy * r[1, 0] + dz * r[2, 0]) - h[0]
    u1 = abs(dx * r[0, 1] + dy * r[1, 1] + dz * r[2, 1]) - h[1]
    u2 = abs(dx * r[0, 2] + dy * r[1, 2] + dz * r[2, 2]) - h[2]
    outside = math.sqrt(max(u0, 0.0) ** 2 + max(u1, 0.0) ** 2 + max(u2, 0.0) ** 2)
    return outside + min(max(u0, max(u1, u2)), 0.0)


@numba.njit(cache=True, nogil=True)
def _scene_rows(
    lo,
    hi,
    frames,
    sph_frame,
    sph_c,
    sph_r,
    ee_mask,
    link_mask,
    pairs,
    box_c,
    box_h,
    box_r,
    target,
    elec,
    out,
):
    n_sph = sph_frame.shape[0]
    n_box = box_c.shape[0]
    n_pair = pairs.shape[0]
    n_ee = frames.shape[1] - 1
    w = np.empty((n_sph, 3))
    for b in range(lo, hi):
        for s in range(n_sph):
            f = frames[b, sph_frame[s]]
            for i in range(3):
                w[s, i] = (
                    f[i, 0] * sph_c[s, 0] + f[i, 1] * sph_c[s, 1] + f[i, 2] * sph_c[s, 2] + f[i, 3]
                )
        px, py, pz = frames[b, n_ee, 0, 3], frames[b, n_ee, 1, 3], frames[b, n_ee, 2, 3]
        min_obst = np.inf
        min_all = np.inf
        ee_sum = 0.0
        link_sum = 0.0
        ee_target = 0.0
        above_e = 0.0
        above_o = 0.0
        for k in range(n_box):
            c, h, r = box_c[k], box_h[k], box_r[k]
            ee_min = np.inf
            link_min = np.inf
            box_min = np.inf
            for s in range(n_sph):
                d = _box_sd(w[s, 0], w[s, 1], w[s, 2], c, h, r) - sph_r[s]
                box_min = min(box_min, d)
                if ee_mask[s]:
                    ee_min = min(ee_min, d)
                elif link_mask[s]:
                    link_min = min(link_min, d)
            min_all = min(min_all, box_min)
            if k == target:
                ee_target = _box_sd(px, py, pz, c, h, r)
            else:
                min_obst = min(min_obst, box_min)
                ee_sum += ee_min
                link_sum += link_min
            if k > 0:
                dx, dy, dz = px - c[0], py - c[1], pz - c[2]
                u0 = dx * r[0, 0] + dy * r[1, 0] + dz * r[2, 0]
                u1 = dx * r[0, 1] + dy * r[1, 1] + dz * r[2, 1]
                u2 = dx * r[0, 2] + dy * r[1, 2] + dz * r[2, 2]
                if abs(u0) <= h[0] and abs(u1) <= h[1] and u2 > h[2]:
                    if elec[k]:
                        above_e = 1.0
                    else:
                        above_o = 1.0
        self_min = np.inf
        for m in range(n_pair):
            i, j = pairs[m, 0], pairs[m, 1]
            gap = math.sqrt(
                (w[i, 0] - w[j, 0]) ** 2 + (w[i, 1] - w[j, 1]) ** 2 + (w[i, 2] - w[j, 2]) ** 2
            )
            self_min = min(self_min, gap - sph_r[i] - sph_r[j])
        n_obst = max(n_box - 1, 1)
        out[b, 0] = min_obst
        out[b, 1] = ee_target
        out[b, 2] = ee_sum / n_obst
        out[b, 3] = link_sum / n_obst
        out[b, 4] = self_min
        out[b, 5] = above_e
        out[b, 6] = above_o
        out[b, 7] = min(min_all, self_min)
