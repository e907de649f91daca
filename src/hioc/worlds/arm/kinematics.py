"""Serial arms described by Denavit-Hartenberg tables: batched forward kinematics and Jacobians.

An :class:`Arm` is a frozen record of everything the arm world needs to know about a robot: its DH
table in either convention, its joint limits, a fixed flange row, a tool transform, where its base
sits in the world, and a sphere model of its links (see :mod:`hioc.worlds.arm.robots` for the WAM
and the Panda).

Conventions
-----------
Every row of a DH table is ``(a, alpha, d, theta_offset)`` in metres and radians; joint ``i`` adds
``q[i]`` to ``theta_offset``.

* ``"standard"`` (Spong, Barrett's libbarrett): ``T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)``; joint
  ``i`` turns about the z axis of frame ``i - 1``.
* ``"modified"`` (Craig, Franka's documentation): ``T_i = Rx(alpha) Tx(a) Rz(theta) Tz(d)``, with
  ``a`` and ``alpha`` those of the previous link; joint ``i`` turns about the z axis of frame ``i``.

Frames
------
:func:`forward_kinematics` returns ``n + 1`` world poses for ``n`` joints: the frames of links
``1..n`` and the end-effector frame ``base @ T_1 ... T_n @ T_flange @ tool``. The base frame itself
(``arm.base``) does not move and is not repeated. In the sphere model, frame index 0 is the base
and index ``k`` (1-based) is entry ``k - 1`` of the returned array.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hioc._validation import as_float_array, check_param
from hioc.errors import InvalidParameterError

__all__ = [
    "Arm",
    "dh_transforms",
    "forward_kinematics",
    "jacobian",
    "sphere_centers",
]

Convention = Literal["standard", "modified"]

MAX_METRES = 1e6
"""Largest coordinate (metres) the arm world takes: a thousand kilometres, far beyond any scene,
and far below where squared distances overflow."""


def check_frames(arm: Arm, frames: object) -> np.ndarray:
    """Frames (B, n + 1, 4, 4) as returned by :func:`forward_kinematics`, finite, as float64."""
    n = arm.n_joints
    expected = f"(B, {n + 1}, 4, 4)"
    arr = as_float_array(frames, "frames", expected)
    if arr.ndim != 4 or arr.shape[1:] != (n + 1, 4, 4):
        raise InvalidParameterError(
            f"frames must have shape {expected} for arm {arm.name!r} (the output of "
            f"forward_kinematics: {n} link frames and the end-effector frame); got shape "
            f"{arr.shape}."
        )
    if not np.all(np.isfinite(arr)):
        b = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidParameterError(
            f"frames holds NaN or inf (first in configuration {b}); compute them with "
            "forward_kinematics from finite joint angles."
        )
    if arr.size and np.abs(arr).max() > MAX_METRES:
        raise InvalidParameterError(
            f"frames holds {float(np.abs(arr).max()):.3g}, beyond {MAX_METRES:g} (metres); compute "
            "them with forward_kinematics."
        )
    return arr


def _as_matrix(value: object, shape: tuple[int, ...], what: str, owner: str) -> np.ndarray:
    arr = as_float_array(value, f"The '{what}' of {owner}", str(shape))
    if arr.shape != shape:
        raise InvalidParameterError(
            f"The '{what}' of {owner} must have shape {shape}; got shape {arr.shape}. "
            f"Give {what} as an array of that shape."
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(
            f"The '{what}' of {owner} holds NaN or inf; give finite numbers."
        )
    return arr


@dataclass(frozen=True, eq=False)
class Arm:
    """A serial arm: DH table, joint limits, tool and a sphere model of its links.

    Parameters
    ----------
    name : str
        Name used in messages and reports.
    dh : array of float, shape (n, 4)
        One row ``(a, alpha, d, theta_offset)`` per revolute joint (metres, radians).
    convention : {"standard", "modified"}
        DH convention of ``dh`` and ``flange`` (see the module docstring).
    lower, upper : array of float, shape (n,)
        Joint limits in radians, ``lower < upper``.
    sphere_frames : array of int, shape (S,)
        Frame each collision sphere rides on: 0 is the base, ``k`` in ``1..n`` is link ``k`` and
        ``n + 1`` the end-effector frame.
    sphere_centers : array of float, shape (S, 3)
        Sphere centres in their frame (metres).
    sphere_radii : array of float, shape (S,)
        Sphere radii (metres, > 0).
    flange : array of float, shape (4,)
        A fixed DH row from the last link to the flange, in the same convention (zeros: none).
    tool : array of float, shape (4, 4)
        Rigid transform from the flange to the end-effector (tool centre point) frame.
    base : array of float, shape (4, 4)
        Pose of the arm's base frame in the world.
    sphere_groups : array of int, shape (S,), optional
        Self-collision groups: spheres ``i`` and ``j`` are checked against each other only when
        ``|group_i - group_j| >= 2``. Defaults to ``sphere_frames`` (non-adjacent links).
    ee_spheres_from : int, optional
        Spheres on frames ``>= ee_spheres_from`` form the end-effector (hand); defaults to ``n``.
    elbow_frame : int, optional
        Frame (1-based link index) whose origin is the elbow, for the elbow-clearance feature;
        defaults to ``(n + 1) // 2``.
    tool_axis : array of float, shape (3,)
        Unit vector in the end-effector frame that the tasks want vertical (the "normal").
    source : str
        Where the numbers come from (shown in reports).

    Examples
    --------
    A planar two-link arm (links 0.3 m and 0.2 m) with one sphere at its tip, in standard DH:

    >>> arm = Arm(
    ...     "planar", dh=[[0.3, 0, 0, 0], [0.2, 0, 0, 0]], convention="standard",
    ...     lower=[-3, -3], upper=[3, 3],
    ...     sphere_frames=[3], sphere_centers=[[0, 0, 0]], sphere_radii=[0.02],
    ... )
    >>> forward_kinematics(arm, [0.0, 0.0])[0, -1, :3, 3].round(3).tolist()
    [0.5, 0.0, 0.0]
    """

    name: str
    dh: np.ndarray
    convention: Convention
    lower: np.ndarray
    upper: np.ndarray
    sphere_frames: np.ndarray
    sphere_centers: np.ndarray
    sphere_radii: np.ndarray
    flange: np.ndarray = field(default_factory=lambda: np.zeros(4))
    tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    base: np.ndarray = field(default_factory=lambda: np.eye(4))
    sphere_groups: np.ndarray | None = None
    ee_spheres_from: int | None = None
    elbow_frame: int | None = None
    tool_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    source: str = ""

    def __post_init__(self) -> None:
        check_param("Arm", "name", self.name, str)
        owner = f"Arm {self.name!r}"
        if self.convention not in ("standard", "modified"):
            raise InvalidParameterError(
                f"The 'convention' parameter of {owner} must be one of 'standard', 'modified'. "
                f"Got {self.convention!r} instead."
            )
        dh = as_float_array(self.dh, f"The 'dh' table of {owner}", "(n_joints, 4)")
        if dh.ndim != 2 or dh.shape[1] != 4 or dh.shape[0] < 2:
            raise InvalidParameterError(
                f"The 'dh' table of {owner} must have shape (n_joints, 4) with n_joints >= 2, one "
                f"row (a, alpha, d, theta_offset) per joint; got shape {dh.shape}. "
                "Give one row per revolute joint."
            )
        if not np.all(np.isfinite(dh)):
            raise InvalidParameterError(f"The 'dh' table of {owner} holds NaN or inf.")
        n = dh.shape[0]
        lower = _as_matrix(self.lower, (n,), "lower", owner)
        upper = _as_matrix(self.upper, (n,), "upper", owner)
        bad = np.flatnonzero(lower >= upper)
        if bad.size:
            j = int(bad[0])
            raise InvalidParameterError(
                f"Joint {j} of {owner} has lower limit {lower[j]} >= upper limit {upper[j]}; "
                "each lower limit must be below its upper limit."
            )
        frames = np.asarray(self.sphere_frames)
        if frames.ndim != 1 or frames.size < 1 or not np.issubdtype(frames.dtype, np.integer):
            raise InvalidParameterError(
                f"The 'sphere_frames' of {owner} must be a non-empty 1-D integer array; got shape "
                f"{frames.shape} and dtype {frames.dtype}."
            )
        if frames.min() < 0 or frames.max() > n + 1:
            raise InvalidParameterError(
                f"The 'sphere_frames' of {owner} must lie in 0..{n + 1} (0 base, 1..{n} links, "
                f"{n + 1} end-effector); got values in {int(frames.min())}..{int(frames.max())}."
            )
        s = frames.size
        centers = _as_matrix(self.sphere_centers, (s, 3), "sphere_centers", owner)
        radii = _as_matrix(self.sphere_radii, (s,), "sphere_radii", owner)
        if np.any(radii <= 0):
            raise InvalidParameterError(f"Every sphere radius of {owner} must be > 0.")
        groups = frames if self.sphere_groups is None else np.asarray(self.sphere_groups)
        if groups.shape != (s,) or not np.issubdtype(groups.dtype, np.integer):
            raise InvalidParameterError(
                f"The 'sphere_groups' of {owner} must be an integer array of shape ({s},); got "
                f"shape {groups.shape}."
            )
        ee_from = check_param(
            owner,
            "ee_spheres_from",
            self.ee_spheres_from,
            int,
            0,
            n + 1,
            closed="both",
            allow_none=True,
        )
        ee_from = n if ee_from is None else int(ee_from)
        if not np.any(frames >= ee_from):
            raise InvalidParameterError(
                f"{owner} has no sphere on frames >= ee_spheres_from={ee_from}; the end-effector "
                "needs at least one sphere."
            )
        elbow = (n + 1) // 2 if self.elbow_frame is None else self.elbow_frame
        if (
            isinstance(elbow, bool)
            or not isinstance(elbow, int | np.integer)
            or not 1 <= elbow <= n
        ):
            raise InvalidParameterError(
                f"The 'elbow_frame' of {owner} must be a link index in 1..{n}; got {elbow!r}."
            )
        axis = _as_matrix(self.tool_axis, (3,), "tool_axis", owner)
        if not np.isclose(np.linalg.norm(axis), 1.0, atol=1e-9):
            raise InvalidParameterError(
                f"The 'tool_axis' of {owner} must be a unit vector; got {axis}."
            )
        values = {
            "dh": dh,
            "lower": lower,
            "upper": upper,
            "sphere_frames": frames.astype(np.int64),
            "sphere_centers": centers,
            "sphere_radii": radii,
            "flange": _as_matrix(self.flange, (4,), "flange", owner),
            "tool": _check_rigid(self.tool, "tool", owner),
            "base": _check_rigid(self.base, "base", owner),
            "sphere_groups": groups.astype(np.int64),
            "ee_spheres_from": ee_from,
            "elbow_frame": int(elbow),
            "tool_axis": axis,
        }
        for key, value in values.items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, key, value)

    @property
    def n_joints(self) -> int:
        """Number of revolute joints ``n``."""
        return int(self.dh.shape[0])

    @property
    def n_spheres(self) -> int:
        """Number of collision spheres ``S``."""
        return int(self.sphere_radii.size)

    @property
    def ee_mask(self) -> np.ndarray:
        """Boolean mask (S,) of the end-effector's spheres."""
        return self.sphere_frames >= self.ee_spheres_from

    @property
    def self_pairs(self) -> np.ndarray:
        """Sphere index pairs (P, 2) checked for self-collision (groups at least 2 apart)."""
        i, j = np.triu_indices(self.n_spheres, k=1)
        keep = np.abs(self.sphere_groups[i] - self.sphere_groups[j]) >= 2
        return np.stack([i[keep], j[keep]], axis=1)

    def check_configurations(self, q: object, name: str = "q") -> np.ndarray:
        """Return ``q`` as a float array (B, n), raising if its shape, values or limits are wrong.

        Parameters
        ----------
        q : array_like, shape (n,) or (B, n)
            Joint configurations in radians.
        name : str
            What ``q`` is called in the message (``"start"``, ``"trajectory"``...).

        Returns
        -------
        array of float, shape (B, n)

        Raises
        ------
        InvalidParameterError
            Wrong shape, NaN/inf, or a joint outside ``[lower, upper]`` (by more than 1e-9).
        """
        arr = check_configurations(q, self.n_joints, name, self.name)
        tol = 1e-9
        out = (arr < self.lower - tol) | (arr > self.upper + tol)
        if np.any(out):
            b, j = (int(v) for v in np.argwhere(out)[0])
            raise InvalidParameterError(
                f"{name} of arm {self.name!r}: joint {j} of configuration {b} is "
                f"{arr[b, j]:.4f} rad, "
                f"outside its limits [{self.lower[j]:.4f}, {self.upper[j]:.4f}]. Clip it into the "
                "limits or choose another configuration."
            )
        return arr

    def __repr__(self) -> str:
        n, s = self.n_joints, self.n_spheres
        return f"Arm({self.name!r}, {n} joints, {self.convention} DH, {s} spheres)"


def check_arm(arm: object, owner: str) -> None:
    if not isinstance(arm, Arm):
        raise InvalidParameterError(
            f"{owner} needs an Arm; got {type(arm).__name__}. Pass hioc.worlds.arm.get_arm('wam') "
            "(or 'panda'), or an Arm of your own."
        )


def _check_rigid(value: object, what: str, owner: str) -> np.ndarray:
    arr = _as_matrix(value, (4, 4), what, owner)
    rot = arr[:3, :3]
    if not (np.allclose(rot.T @ rot, np.eye(3), atol=1e-8) and np.allclose(arr[3], [0, 0, 0, 1])):
        raise InvalidParameterError(
            f"The '{what}' of {owner} must be a rigid 4x4 transform (orthonormal rotation, "
            "last row 0 0 0 1)."
        )
    return arr


def check_configurations(q: object, n: int, name: str, arm_name: str) -> np.ndarray:
    arr = as_float_array(q, f"{name} for arm {arm_name!r}", f"({n},) or (B, {n})")
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise InvalidParameterError(
            f"{name} for arm {arm_name!r} must have shape ({n},) or (B, {n}); got shape "
            f"{np.shape(q)}. Give one joint angle per joint."
        )
    if not np.all(np.isfinite(arr)):
        b = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidParameterError(
            f"{name} for arm {arm_name!r} holds NaN or inf (first in configuration {b}); give "
            "finite joint angles."
        )
    return arr


def check_finite_rows(arr: np.ndarray, name: str, row: str) -> None:
    """Raise InvalidParameterError naming the first ``row`` of ``arr`` that holds NaN or inf."""
    if not np.all(np.isfinite(arr)):
        k = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidParameterError(
            f"{name} holds NaN or inf (first in {row} {k}); give finite numbers."
        )


def dh_transforms(rows: np.ndarray, theta: np.ndarray, convention: Convention) -> np.ndarray:
    """Homogeneous transforms of DH rows for a batch of joint angles.

    Parameters
    ----------
    rows : array of float, shape (n, 4)
        ``(a, alpha, d, theta_offset)`` per row.
    theta : array of float, shape (B, n)
        Joint angles added to ``theta_offset``.
    convention : {"standard", "modified"}

    Returns
    -------
    array of float, shape (B, n, 4, 4)
        ``Rz Tz Tx Rx`` (standard) or ``Rx Tx Rz Tz`` (modified) for every row and batch entry.
    """
    a, alpha, d, offset = (rows[:, k] for k in range(4))
    th = theta + offset
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(alpha), np.sin(alpha)
    ca = np.broadcast_to(ca, th.shape)
    sa = np.broadcast_to(sa, th.shape)
    out = np.zeros((*th.shape, 4, 4))
    out[..., 3, 3] = 1.0
    if convention == "standard":
        # Rz(theta) Tz(d) Tx(a) Rx(alpha)
        out[..., 0, 0], out[..., 0, 1], out[..., 0, 2], out[..., 0, 3] = (
            ct,
            -st * ca,
            st * sa,
            a * ct,
        )
        out[..., 1, 0], out[..., 1, 1], out[..., 1, 2], out[..., 1, 3] = (
            st,
            ct * ca,
            -ct * sa,
            a * st,
        )
        out[..., 2, 1], out[..., 2, 2], out[..., 2, 3] = sa, ca, d
    else:
        # Rx(alpha) Tx(a) Rz(theta) Tz(d)
        out[..., 0, 0], out[..., 0, 1], out[..., 0, 3] = ct, -st, a
        out[..., 1, 0], out[..., 1, 1], out[..., 1, 2], out[..., 1, 3] = (
            st * ca,
            ct * ca,
            -sa,
            -sa * d,
        )
        out[..., 2, 0], out[..., 2, 1], out[..., 2, 2], out[..., 2, 3] = (
            st * sa,
            ct * sa,
            ca,
            ca * d,
        )
    return out


def link_frames(arm: Arm, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World frames (B, n + 1, 4, 4) and joint-axis frames (B, n, 4, 4) of clean q (B, n)."""
    b, n = q.shape
    local = dh_transforms(arm.dh, q, arm.convention)
    flange = dh_transforms(arm.flange[None, :], np.zeros((1, 1)), arm.convention)[0, 0]
    frames = np.empty((b, n + 1, 4, 4))
    axes = np.empty((b, n, 4, 4))
    current = np.broadcast_to(arm.base, (b, 4, 4))
    for i in range(n):
        if arm.convention == "standard":
            axes[:, i] = current  # joint i turns about z of the frame before its transform
        current = current @ local[:, i]
        if arm.convention == "modified":
            axes[:, i] = current  # joint i turns about z of its own frame
        frames[:, i] = current
    frames[:, n] = current @ (flange @ arm.tool)
    return frames, axes


def forward_kinematics(arm: Arm, q: object) -> np.ndarray:
    """World poses of every link frame and of the end-effector.

    Parameters
    ----------
    arm : Arm
    q : array_like, shape (n,) or (B, n)
        Joint angles (radians). Limits are not enforced here; see :meth:`Arm.check_configurations`.

    Returns
    -------
    array of float, shape (B, n + 1, 4, 4)
        Frames of links ``1..n`` followed by the end-effector frame (flange then tool).
    """
    check_arm(arm, "forward_kinematics")
    qq = check_configurations(q, arm.n_joints, "q", arm.name)
    return link_frames(arm, qq)[0]


def sphere_centers(arm: Arm, frames: np.ndarray) -> np.ndarray:
    """World centres of the collision spheres.

    Parameters
    ----------
    arm : Arm
    frames : array of float, shape (B, n + 1, 4, 4)
        Output of :func:`forward_kinematics`.

    Returns
    -------
    array of float, shape (B, S, 3)
    """
    check_arm(arm, "sphere_centers")
    frames = check_frames(arm, frames)
    b = frames.shape[0]
    full = np.empty((b, arm.n_joints + 2, 4, 4))
    full[:, 0] = arm.base
    full[:, 1:] = frames
    sel = full[:, arm.sphere_frames]  # (B, S, 4, 4)
    return np.einsum("bsij,sj->bsi", sel[..., :3, :3], arm.sphere_centers) + sel[..., :3, 3]


def jacobian(arm: Arm, q: object) -> tuple[np.ndarray, np.ndarray]:
    """Geometric Jacobian of the end-effector (linear rows first, then angular).

    For a revolute joint with unit axis ``z_i`` through the point ``o_i``, the end-effector at ``p``
    moves with ``z_i x (p - o_i)`` and turns with ``z_i`` per radian.

    Parameters
    ----------
    arm : Arm
    q : array_like, shape (n,) or (B, n)

    Returns
    -------
    J : array of float, shape (B, 6, n)
    frames : array of float, shape (B, n + 1, 4, 4)
        The frames of :func:`forward_kinematics` at ``q``.
    """
    check_arm(arm, "jacobian")
    qq = check_configurations(q, arm.n_joints, "q", arm.name)
    frames, axes = link_frames(arm, qq)
    z = axes[..., :3, 2]  # (B, n, 3)
    o = axes[..., :3, 3]
    p = frames[:, -1, :3, 3]
    jv = np.cross(z, p[:, None, :] - o)
    return np.concatenate([jv, z], axis=2).transpose(0, 2, 1), frames
