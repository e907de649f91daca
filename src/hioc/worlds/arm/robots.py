"""The two 7-DOF arms of papers 001 and 002: the Barrett WAM and the Franka Emika Panda.

Both are mounted with their base frame at the world origin's xy, on a surface at height 0 (the
tables of :mod:`hioc.worlds.arm.scene` have their top at ``z = 0`` and start in front of the robot).

Sources
-------
* WAM kinematics: standard DH table of Barrett's libbarrett ``config/wam7w.conf`` (the 7-DOF WAM
  with wrist): ``alpha/pi = -1/2, 1/2, -1/2, 1/2, -1/2, 1/2, -1/2``, ``a = 0, 0, 0.045, -0.045, 0,
  0, 0``, ``d = 0, 0, 0.55, 0, 0.3, 0, 0.0609`` and a tool plate with ``alpha/pi = 1/2``. The
  base frame sits at the shoulder, 0.346 m above the mounting plate (Barrett WAM user manual).
* WAM joint limits: Barrett's WAM kinematics page ("Joint ranges and conversion factors",
  support.barrett.com/wiki/WAM/KinematicsJointRangesConversionFactors) and libbarrett's
  ``joint_lower_limits`` / ``joint_upper_limits``: ``[-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0]``
  to ``[2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0]`` rad.
* WAM spheres: authored here from the link geometry (shoulder housing, 0.13 m tubes of the upper
  arm, the elbow housing, the forearm tube, the spherical wrist and a closed BarrettHand BH8-280).
* Panda kinematics and limits: Franka Control Interface documentation, "Robot and interface
  specifications" (frankaemika.github.io/docs/control_parameters.html): modified DH ``a = 0, 0, 0,
  0.0825, -0.0825, 0, 0.088``, ``d = 0.333, 0, 0.316, 0, 0.384, 0, 0``, ``alpha = 0, -pi/2, pi/2,
  pi/2, -pi/2, pi/2, pi/2``, flange ``d = 0.107``; limits ``q_min = [-2.8973, -1.7628, -2.8973,
  -3.0718, -2.8973, -0.0175, -2.8973]``, ``q_max = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973,
  3.7525, 2.8973]`` rad. The Franka hand is turned by -pi/4 about the flange's z axis and its
  tool centre point is 0.1034 m beyond the flange.
* Panda spheres: the collision spheres of NVIDIA's Lula / Isaac Sim robot description for the
  Franka (``franka`` ``robot_descriptor.yaml``, the model cuRobo's and RMPflow's Franka planners
  use),
  given there in the URDF link frames, which coincide with the modified-DH frames above. We keep
  the large spheres of every link, merge the two thin rows along link 5 into one row, and move the
  hand and finger spheres (fingers at 0.025 m opening) into the tool frame.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from hioc.errors import InvalidParameterError
from hioc.worlds.arm.kinematics import Arm

__all__ = ["ARMS", "get_arm", "panda", "wam"]

_PI = np.pi


def _translate(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = x, y, z
    return t


def _rot_z(angle: float) -> np.ndarray:
    t = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    t[:2, :2] = [[c, -s], [s, c]]
    return t


@cache
def wam() -> Arm:
    """The 7-DOF Barrett WAM with a BarrettHand (libbarrett ``wam7w.conf``; see module docstring).

    Frames: base at the shoulder (0.346 m above the mount), links 1..7, and the end-effector 0.12 m
    beyond the tool plate, between the closed fingers. 24 spheres.
    """
    dh = np.array(
        [
            # a       alpha        d       theta_offset
            [0.0, -_PI / 2, 0.0, 0.0],
            [0.0, _PI / 2, 0.0, 0.0],
            [0.045, -_PI / 2, 0.55, 0.0],
            [-0.045, _PI / 2, 0.0, 0.0],
            [0.0, -_PI / 2, 0.3, 0.0],
            [0.0, _PI / 2, 0.0, 0.0],
            [0.0, -_PI / 2, 0.0609, 0.0],
        ]
    )
    # (frame, group, x, y, z, radius). Frame 0 is the base (shoulder centre), frame k link k, 8 the
    # end-effector. Groups order the bodies along the chain; non-adjacent groups are checked for
    # self-collision. At q = 0 the arm stands straight up along the world z axis.
    spheres = [
        # base tower below the shoulder, down to the mounting plate at z = -0.346
        (0, 0, 0.0, 0.0, -0.22, 0.11),
        (0, 0, -0.06, 0.0, -0.30, 0.10),
        # shoulder housing (turns with joint 1)
        (1, 1, 0.0, 0.0, 0.0, 0.12),
        # upper arm: along z of frame 2 from the shoulder to the elbow (0.55 m)
        (2, 2, 0.0, 0.0, 0.17, 0.065),
        (2, 2, 0.0, 0.0, 0.27, 0.065),
        (2, 2, 0.0, 0.0, 0.37, 0.065),
        (2, 2, 0.0, 0.0, 0.47, 0.065),
        # elbow housing at the origin of frame 3 (its z axis is the elbow axis)
        (3, 3, 0.0, 0.0, 0.0, 0.08),
        (3, 3, -0.045, 0.0, 0.0, 0.07),
        # forearm: along z of frame 4 from the elbow to the wrist centre (0.3 m)
        (4, 4, 0.0, 0.0, 0.09, 0.05),
        (4, 4, 0.0, 0.0, 0.16, 0.05),
        (4, 4, 0.0, 0.0, 0.23, 0.05),
        # spherical wrist at the origin of frame 5
        (5, 5, 0.0, 0.0, 0.0, 0.06),
        # BarrettHand on the end-effector frame (tool plate at z = -0.12): palm, then three fingers
        (8, 6, 0.0, 0.0, -0.085, 0.055),
        (8, 6, 0.0, 0.0, -0.035, 0.05),
        (8, 6, 0.025, 0.0, 0.01, 0.03),
        (8, 6, -0.0125, 0.0217, 0.01, 0.03),
        (8, 6, -0.0125, -0.0217, 0.01, 0.03),
        (8, 6, 0.02, 0.0, 0.05, 0.022),
        (8, 6, -0.01, 0.0173, 0.05, 0.022),
        (8, 6, -0.01, -0.0173, 0.05, 0.022),
        (8, 6, 0.012, 0.0, 0.08, 0.015),
        (8, 6, -0.006, 0.0104, 0.08, 0.015),
        (8, 6, -0.006, -0.0104, 0.08, 0.015),
    ]
    s = np.array(spheres)
    return Arm(
        name="wam",
        dh=dh,
        convention="standard",
        lower=np.array([-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0]),
        upper=np.array([2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0]),
        sphere_frames=s[:, 0].astype(np.int64),
        sphere_groups=s[:, 1].astype(np.int64),
        sphere_centers=s[:, 2:5],
        sphere_radii=s[:, 5],
        flange=np.array([0.0, _PI / 2, 0.0, 0.0]),
        tool=_translate(0.0, 0.0, 0.12),
        base=_translate(0.0, 0.0, 0.346),
        ee_spheres_from=8,
        elbow_frame=3,
        tool_axis=np.array([0.0, 0.0, 1.0]),
        source="libbarrett wam7w.conf (DH), Barrett WAM wiki (limits), spheres authored in hioc",
    )


_TCP = 0.1034  # Franka hand: tool centre point beyond the flange (metres)


def _panda_hand_spheres() -> list[tuple[int, int, float, float, float, float]]:
    """Hand and finger spheres of the Lula Franka model, moved from the hand to the tool frame."""
    out = []
    for y in (-0.075, -0.045, -0.015, 0.015, 0.045, 0.075):
        out.append((8, 8, 0.0, y, 0.01 - _TCP, 0.029))
        out.append((8, 8, 0.0, y, 0.05 - _TCP, 0.025))
    finger_base = 0.0584  # finger joints sit 0.0584 m beyond the hand frame
    for side, ys in ((1.0, (0.018, 0.02)), (-1.0, (-0.009, -0.012))):
        for y, z in zip(ys, (0.0, 0.034), strict=True):
            out.append((8, 8, 0.0, side * 0.025 + y, finger_base + z - _TCP, 0.02))
    return out


@cache
def panda() -> Arm:
    """The Franka Emika Panda with the Franka hand (Franka documentation; see module docstring).

    Frames: base (link 0), links 1..7 (modified DH), and the end-effector at the hand's tool
    centre point (flange, then -pi/4 about z, then 0.1034 m along z). 46 spheres.
    """
    dh = np.array(
        [
            # a        alpha       d      theta_offset   (Craig: a, alpha of the previous link)
            [0.0, 0.0, 0.333, 0.0],
            [0.0, -_PI / 2, 0.0, 0.0],
            [0.0, _PI / 2, 0.316, 0.0],
            [0.0825, _PI / 2, 0.0, 0.0],
            [-0.0825, -_PI / 2, 0.384, 0.0],
            [0.0, _PI / 2, 0.0, 0.0],
            [0.088, _PI / 2, 0.0, 0.0],
        ]
    )
    spheres = [
        (0, 0, 0.0, 0.0, 0.05, 0.047),
        (1, 1, 0.0, -0.08, 0.0, 0.063),
        (1, 1, 0.0, -0.03, 0.0, 0.063),
        (1, 1, 0.0, 0.0, -0.12, 0.063),
        (1, 1, 0.0, 0.0, -0.17, 0.063),
        (2, 2, 0.0, 0.0, 0.03, 0.063),
        (2, 2, 0.0, 0.0, 0.08, 0.063),
        (2, 2, 0.0, -0.12, 0.0, 0.063),
        (2, 2, 0.0, -0.17, 0.0, 0.063),
        (3, 3, 0.0, 0.0, -0.06, 0.053),
        (3, 3, 0.0, 0.0, -0.1, 0.063),
        (3, 3, 0.08, 0.06, 0.0, 0.058),
        (3, 3, 0.08, 0.02, 0.0, 0.058),
        (4, 4, 0.0, 0.0, 0.02, 0.058),
        (4, 4, 0.0, 0.0, 0.06, 0.058),
        (4, 4, -0.08, 0.109, 0.0, 0.063),
        (4, 4, -0.08, 0.06, 0.0, 0.058),
        (5, 5, 0.0, 0.055, 0.0, 0.063),
        (5, 5, 0.0, 0.075, 0.0, 0.063),
        (5, 5, 0.0, 0.0, -0.22, 0.063),
        (5, 5, 0.0, 0.05, -0.18, 0.053),
        (5, 5, 0.0, 0.08, -0.14, 0.03),
        (5, 5, 0.0, 0.085, -0.11, 0.03),
        (5, 5, 0.0, 0.09, -0.08, 0.03),
        (5, 5, 0.0, 0.095, -0.05, 0.03),
        (6, 6, 0.0, 0.0, 0.0, 0.063),
        (6, 6, 0.08, 0.03, 0.0, 0.063),
        (6, 6, 0.08, -0.01, 0.0, 0.063),
        (7, 7, 0.0, 0.0, 0.07, 0.053),
        (7, 7, 0.02, 0.04, 0.08, 0.026),
        (7, 7, 0.04, 0.02, 0.08, 0.026),
        *_panda_hand_spheres(),
    ]
    s = np.array(spheres)
    groups = s[:, 1].astype(np.int64)
    # The wrist (links 6, 7) and the hand are one rigid cluster in the self-collision check, as in
    # the allowed-collision matrix of Franka's MoveIt configuration.
    groups = np.where(groups >= 6, 6, groups)
    return Arm(
        name="panda",
        dh=dh,
        convention="modified",
        lower=np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]),
        upper=np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]),
        sphere_frames=s[:, 0].astype(np.int64),
        sphere_groups=groups,
        sphere_centers=s[:, 2:5],
        sphere_radii=s[:, 5],
        flange=np.array([0.0, 0.0, 0.107, 0.0]),
        tool=_rot_z(-_PI / 4) @ _translate(0.0, 0.0, _TCP),
        base=np.eye(4),
        ee_spheres_from=8,
        elbow_frame=4,
        tool_axis=np.array([0.0, 0.0, 1.0]),
        source="Franka FCI documentation (DH, limits), NVIDIA Lula Franka description (spheres)",
    )


ARMS = {"wam": wam, "panda": panda}


def get_arm(name: str | Arm) -> Arm:
    """The built-in arm ``name`` (``"wam"`` or ``"panda"``); an :class:`Arm` passes through."""
    if isinstance(name, Arm):
        return name
    if not isinstance(name, str) or name not in ARMS:
        raise InvalidParameterError(
            f"Unknown arm {name!r}; choose one of {', '.join(map(repr, ARMS))} or pass an Arm."
        )
    return ARMS[name]()
