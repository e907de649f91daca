"""The binary histogram state features of paper 002 (Sec. 4.1), for many configurations at once.

Each configuration ``q`` gives a handful of continuous quantities (distances, angles, offsets; see
:data:`QUANTITIES`); each quantity is cut into bins by a :class:`HistogramGroup`, and the feature
vector is the concatenation of the one-hot bin indicators of all groups: about 100 binary features,
exactly one active per group. They are stored compactly as the bin index of every group,
:class:`ArmFeatures` (``uint8`` (N, G), 16 bytes a node), and expanded on demand to the scipy CSR
one-hot matrix (N, D) that :class:`hioc.Graph` takes as ``node_features``.

The quantities, for the end-effector (tool) point ``p``, tool axis ``a`` and target centre ``t``:

* ``min_obstacle_distance``: smallest signed distance of any sphere to any obstacle (table and
  objects other than the target);
* ``ee_target_distance``: signed distance of ``p`` to the target box;
* ``ee_mean_obstacle_distance`` / ``links_mean_obstacle_distance``: mean over obstacles of the
  smallest distance from the hand's spheres / the other moving links' spheres;
* ``self_collision_distance``: smallest distance between spheres of non-adjacent links;
* ``elbow_clearance``: height of the elbow above the table top;
* ``normal_deviation``: angle (degrees) between ``a`` and the upright direction (default straight
  down: a top grasp keeps a cup upright when the tool axis points down);
* ``joint6_change``, ``joint7_change``: ``|q_j - q_start_j|`` of the last two joints (radians);
* ``target_dx``, ``target_dy``, ``target_dz``: ``p - t`` in the world (approach direction);
* ``right_of_target``: 1 when ``p`` is on the robot's right of the target (``p_y < t_y``);
* ``above_electronic``, ``above_other``: 1 when ``p`` is over the footprint and above the top of an
  electronic object / of any other object;
* ``constant``: 1.
"""

from __future__ import annotations

import itertools
import math
import numbers
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse as sp

from hioc._validation import as_float_array, check_choice, check_param
from hioc.errors import InvalidParameterError
from hioc.worlds.arm.distance import scene_distances, scene_distances_numpy
from hioc.worlds.arm.kinematics import check_configurations, link_frames
from hioc.worlds.arm.scene import Scene

__all__ = [
    "DEFAULT_GROUPS",
    "QUANTITIES",
    "ArmFeatures",
    "HistogramGroup",
    "angle_deg",
    "arm_features",
    "arm_quantities",
    "bin_quantities",
]

QUANTITIES = (
    "min_obstacle_distance",
    "ee_target_distance",
    "ee_mean_obstacle_distance",
    "links_mean_obstacle_distance",
    "self_collision_distance",
    "elbow_clearance",
    "normal_deviation",
    "joint6_change",
    "joint7_change",
    "target_dx",
    "target_dy",
    "target_dz",
    "right_of_target",
    "above_electronic",
    "above_other",
    "constant",
)

DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class HistogramGroup:
    """A histogram over one quantity: bin ``k`` holds values in ``[edges[k-1], edges[k])``.

    Parameters
    ----------
    quantity : str
        One of :data:`QUANTITIES`.
    edges : tuple of float
        Increasing interior bin edges; ``len(edges) + 1`` bins (the outer ones unbounded). Empty for
        the constant feature.
    unit : str
        Unit of the quantity (for labels).
    """

    quantity: str
    edges: tuple[float, ...]
    unit: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.quantity, str) or self.quantity not in QUANTITIES:
            raise InvalidParameterError(
                f"Unknown quantity {self.quantity!r} of HistogramGroup; choose one of "
                f"{', '.join(QUANTITIES)}."
            )
        try:
            items = tuple(self.edges)
        except TypeError:  # not a sequence
            items = None
        if items is None or not all(
            isinstance(e, numbers.Real) and not isinstance(e, bool) and math.isfinite(e)
            for e in items
        ):
            raise InvalidParameterError(
                f"The edges of HistogramGroup {self.quantity!r} must be finite numbers; got "
                f"{self.edges!r}. Give increasing interior bin edges, () for a constant feature."
            )
        edges = tuple(float(e) for e in items)
        if any(b <= a for a, b in itertools.pairwise(edges)) or len(edges) > 254:
            raise InvalidParameterError(
                f"The edges of HistogramGroup {self.quantity!r} must be strictly increasing and at "
                f"most 254; got {self.edges!r}."
            )
        object.__setattr__(self, "edges", edges)

    @property
    def n_bins(self) -> int:
        """Number of bins (features) of the group."""
        return len(self.edges) + 1

    def labels(self) -> list[str]:
        """Human-readable names of the bins."""
        if not self.edges:
            return [self.quantity]
        lows = ["-inf", *(f"{e:g}" for e in self.edges)]
        highs = [*(f"{e:g}" for e in self.edges), "inf"]
        unit = f" {self.unit}" if self.unit else ""
        return [
            f"{self.quantity} in [{lo}, {hi}){unit}" for lo, hi in zip(lows, highs, strict=True)
        ]


_DIST = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6)
_OFFSET = (-0.3, -0.15, -0.05, 0.05, 0.15, 0.3)
_JOINT = (0.1, 0.2, 0.4, 0.7, 1.0)
_FLAG = (0.5,)

DEFAULT_GROUPS: tuple[HistogramGroup, ...] = (
    HistogramGroup("min_obstacle_distance", (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.45), "m"),
    HistogramGroup("ee_target_distance", (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.65, 0.8), "m"),
    HistogramGroup("ee_mean_obstacle_distance", _DIST, "m"),
    HistogramGroup("links_mean_obstacle_distance", _DIST, "m"),
    HistogramGroup("self_collision_distance", (0.0, 0.02, 0.05, 0.1, 0.15, 0.25, 0.4), "m"),
    HistogramGroup("elbow_clearance", (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7), "m"),
    HistogramGroup("normal_deviation", (5.0, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0, 90.0), "deg"),
    HistogramGroup("joint6_change", _JOINT, "rad"),
    HistogramGroup("joint7_change", _JOINT, "rad"),
    HistogramGroup("target_dx", _OFFSET, "m"),
    HistogramGroup("target_dy", _OFFSET, "m"),
    HistogramGroup("target_dz", _OFFSET, "m"),
    HistogramGroup("right_of_target", _FLAG),
    HistogramGroup("above_electronic", _FLAG),
    HistogramGroup("above_other", _FLAG),
    HistogramGroup("constant", ()),
)
"""The 100 features used by the arm experiments (16 groups, one bin active in each)."""


@dataclass(frozen=True, eq=False)
class ArmFeatures:
    """Binary histogram features of N configurations, stored as one bin index per group.

    Parameters
    ----------
    bins : array of uint8, shape (N, G)
        Active bin of every group for every configuration.
    groups : tuple of HistogramGroup, length G

    Attributes
    ----------
    offsets : array of int, shape (G + 1,)
        Column of the first feature of every group in the one-hot matrix; ``offsets[-1] == D``.
    """

    bins: np.ndarray
    groups: tuple[HistogramGroup, ...]
    offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "groups", _check_groups(self.groups, "ArmFeatures.groups"))
        bins = np.asarray(self.bins)
        if bins.ndim != 2 or bins.shape[1] != len(self.groups) or bins.dtype != np.uint8:
            raise InvalidParameterError(
                f"ArmFeatures.bins must be a uint8 array of shape (N, {len(self.groups)}); got "
                f"shape {bins.shape} and dtype {bins.dtype}."
            )
        sizes = np.array([g.n_bins for g in self.groups])
        if bins.size and np.any(bins.max(axis=0) >= sizes):
            g = int(np.flatnonzero(bins.max(axis=0) >= sizes)[0])
            raise InvalidParameterError(
                f"ArmFeatures.bins holds bin {int(bins[:, g].max())} for group "
                f"{self.groups[g].quantity!r}, which has {sizes[g]} bins."
            )
        object.__setattr__(
            self, "offsets", np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        )

    @property
    def n_nodes(self) -> int:
        """Number of configurations N."""
        return int(self.bins.shape[0])

    @property
    def n_features(self) -> int:
        """Total number of binary features D."""
        return int(self.offsets[-1])

    @property
    def names(self) -> list[str]:
        """Names of the D features, group by group."""
        return [label for g in self.groups for label in g.labels()]

    @property
    def columns(self) -> np.ndarray:
        """Column index (N, G) of every active feature in the one-hot matrix."""
        return self.bins.astype(np.int64) + self.offsets[:-1]

    def to_csr(self) -> sp.csr_matrix:
        """The one-hot feature matrix (N, D), float64, with exactly G ones per row."""
        n, g = self.bins.shape
        cols = self.columns.ravel()
        indptr = np.arange(0, n * g + 1, g, dtype=np.int64)
        return sp.csr_matrix((np.ones(n * g), cols, indptr), shape=(n, self.n_features))

    def to_dense(self) -> np.ndarray:
        """The one-hot matrix (N, D) as a dense float array (small N only)."""
        return self.to_csr().toarray()

    def costs(self, weights: object) -> np.ndarray:
        """Node costs ``f(q) @ w`` (N,) without building the one-hot matrix."""
        w = as_float_array(weights, "weights", f"({self.n_features},)")
        if w.shape != (self.n_features,):
            raise InvalidParameterError(
                f"weights must have shape ({self.n_features},); got {w.shape}."
            )
        if not np.all(np.isfinite(w)):
            k = int(np.flatnonzero(~np.isfinite(w))[0])
            raise InvalidParameterError(
                f"weights hold NaN or inf (first at {k}, feature {self.names[k]!r}); give finite "
                "weights."
            )
        return w[self.columns].sum(axis=1)


Backend = Literal["numba", "numpy"]


def _prepare(
    scene: Scene, q: object, start: object | None, upright: object, backend: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated configurations (B, n), start (n,) and upright direction (3,)."""
    if not isinstance(scene, Scene):
        raise InvalidParameterError(f"Arm features need a Scene; got {type(scene).__name__}.")
    check_choice("arm_features", "backend", backend, ("numba", "numpy"))
    arm = scene.arm
    qq = check_configurations(q, arm.n_joints, "q", arm.name)
    if start is None:
        ref = np.zeros(arm.n_joints)
    else:
        ref = check_configurations(start, arm.n_joints, "start", arm.name)
        if ref.shape[0] != 1:
            raise InvalidParameterError(
                f"start for arm {arm.name!r} must be one configuration, shape ({arm.n_joints},); "
                f"got shape {np.shape(start)}."
            )
        ref = ref[0]
    up = as_float_array(upright, "upright", "(3,)")
    if up.shape != (3,) or not np.isclose(np.linalg.norm(up), 1.0):
        raise InvalidParameterError(f"upright must be a unit 3-vector; got {upright!r}.")
    return qq, ref, up


def arm_quantities(
    scene: Scene,
    q: object,
    *,
    start: object | None = None,
    upright: object = DOWN,
    backend: Backend = "numba",
) -> dict[str, np.ndarray]:
    """The continuous quantities behind the features, for a batch of configurations.

    Parameters
    ----------
    scene : Scene
    q : array_like, shape (n,) or (B, n)
        Configurations (radians).
    start : array_like, shape (n,), optional
        Reference for the joint-change quantities (the start of the task); zeros when omitted.
    upright : array_like, shape (3,)
        World direction the tool axis should keep (default straight down).
    backend : {"numba", "numpy"}
        Compiled distance kernel, or its plain-numpy twin (slower, same numbers).

    Returns
    -------
    dict of str to array of float, shape (B,)
        One entry per name in :data:`QUANTITIES`.
    """
    qq, ref, up = _prepare(scene, q, start, upright, backend)
    return _quantities(scene, qq, ref, up, backend)


def _quantities(
    scene: Scene, q: np.ndarray, ref: np.ndarray, up: np.ndarray, backend: str = "numba"
) -> dict[str, np.ndarray]:
    arm = scene.arm
    frames = link_frames(arm, q)[0]
    b = q.shape[0]
    ee = frames[:, -1]
    p = ee[:, :3, 3]
    geo = (scene_distances if backend == "numba" else scene_distances_numpy)(scene, frames)
    axis = ee[:, :3, :3] @ arm.tool_axis
    t = scene.target_box.center
    return {
        "min_obstacle_distance": geo[:, 0],
        "ee_target_distance": geo[:, 1],
        "ee_mean_obstacle_distance": geo[:, 2],
        "links_mean_obstacle_distance": geo[:, 3],
        "self_collision_distance": geo[:, 4],
        "elbow_clearance": frames[:, arm.elbow_frame - 1, 2, 3] - scene.table.top,
        "normal_deviation": angle_deg(axis, up),
        "joint6_change": np.abs(q[:, -2] - ref[-2]),
        "joint7_change": np.abs(q[:, -1] - ref[-1]),
        "target_dx": p[:, 0] - t[0],
        "target_dy": p[:, 1] - t[1],
        "target_dz": p[:, 2] - t[2],
        "right_of_target": (p[:, 1] < t[1]).astype(np.float64),
        "above_electronic": geo[:, 5],
        "above_other": geo[:, 6],
        "constant": np.ones(b),
    }


def _check_groups(groups: object, name: str) -> tuple[HistogramGroup, ...]:
    try:
        out = tuple(groups)  # type: ignore[arg-type]
    except TypeError:  # not a sequence
        out = ()
    if not out or not all(isinstance(g, HistogramGroup) for g in out):
        raise InvalidParameterError(
            f"{name} must be a non-empty sequence of HistogramGroup (for example DEFAULT_GROUPS); "
            f"got {groups!r}."
        )
    return out


def angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle in degrees between the rows of ``u`` (B, 3) and ``v`` (3,) or (B, 3), via atan2.

    ``atan2(|u x v|, u . v)`` stays accurate near 0 and 180 degrees, where ``arccos`` of a rounded
    cosine loses half its digits.
    """
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(u * v, axis=-1)))


def bin_quantities(
    quantities: dict[str, np.ndarray], groups: tuple[HistogramGroup, ...] = DEFAULT_GROUPS
) -> np.ndarray:
    """Bin index (B, G) uint8 of every group, ``searchsorted(edges, value, side="right")``."""
    groups = _check_groups(groups, "groups")
    missing = [g.quantity for g in groups if g.quantity not in quantities]
    if missing:
        raise InvalidParameterError(
            f"quantities lack {missing[0]!r} (and {len(missing) - 1} more), needed by the histogram "
            "groups; pass the dict that arm_quantities returns."
        )
    cols = [
        np.searchsorted(np.asarray(g.edges), quantities[g.quantity], side="right").astype(np.uint8)
        if g.edges
        else np.zeros(len(quantities[g.quantity]), dtype=np.uint8)
        for g in groups
    ]
    return np.stack(cols, axis=1)


def arm_features(
    scene: Scene,
    q: object,
    *,
    start: object | None = None,
    upright: object = DOWN,
    groups: tuple[HistogramGroup, ...] = DEFAULT_GROUPS,
    chunk_size: int = 4096,
    backend: Backend = "numba",
) -> ArmFeatures:
    """Binary histogram features of every configuration (every node of a joint-space graph).

    Parameters
    ----------
    scene : Scene
    q : array_like, shape (N, n)
        Configurations, for example the nodes of a roadmap.
    start : array_like, shape (n,), optional
        Start configuration of the task (reference of the joint-change features).
    upright : array_like, shape (3,)
        World direction the tool axis should keep.
    groups : tuple of HistogramGroup
        Histogram layout; :data:`DEFAULT_GROUPS` gives the 100 features of paper 002.
    chunk_size : int
        Configurations processed at once (about 2 kB of scratch memory each).
    backend : {"numba", "numpy"}
        Compiled distance kernel, or its plain-numpy twin (slower, same numbers).

    Returns
    -------
    ArmFeatures
        ``.bins`` (N, G) uint8; ``.to_csr()`` gives the (N, D) one-hot matrix.
    """
    check_param("arm_features", "chunk_size", chunk_size, int, 1, None, closed="left")
    qq, ref, up = _prepare(scene, q, start, upright, backend)
    groups = _check_groups(groups, "groups")
    out = np.empty((qq.shape[0], len(groups)), dtype=np.uint8)
    for lo in range(0, qq.shape[0], chunk_size):
        hi = min(lo + chunk_size, qq.shape[0])
        out[lo:hi] = bin_quantities(_quantities(scene, qq[lo:hi], ref, up, backend), groups)
    return ArmFeatures(out, groups)
