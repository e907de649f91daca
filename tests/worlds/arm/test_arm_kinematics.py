"""FK against hand-checked poses and a product-of-exponentials model; IK round trips."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from hioc.errors import ConvergenceError, InvalidParameterError
from hioc.worlds.arm import Arm, forward_kinematics, inverse_kinematics, jacobian, panda, wam
from hioc.worlds.arm.kinematics import dh_transforms

ARMS = {"wam": wam(), "panda": panda()}


def _random_q(arm: Arm, seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(arm.lower, arm.upper, size=(n, arm.n_joints))


# --------------------------------------------------------------------------- hand-checked poses


def test_wam_zero_pose_stands_straight_up():
    f = forward_kinematics(wam(), np.zeros(7))[0]
    # mount 0.346, upper arm 0.55, forearm 0.3, tool plate 0.0609, hand 0.12; offsets cancel
    np.testing.assert_allclose(f[-1, :3, 3], [0, 0, 0.346 + 0.55 + 0.3 + 0.0609 + 0.12], atol=1e-12)
    np.testing.assert_allclose(f[-1, :3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(f[2, :3, 3], [0.045, 0, 0.346 + 0.55], atol=1e-12)  # elbow


def test_wam_shoulder_pitch_quarter_turn_points_forward():
    q = np.zeros(7)
    q[1] = np.pi / 2  # joint 2 turns about +y at q = 0: the straight arm tips over to +x
    f = forward_kinematics(wam(), q)[0]
    np.testing.assert_allclose(f[-1, :3, 3], [0.55 + 0.3 + 0.0609 + 0.12, 0, 0.346], atol=1e-12)
    np.testing.assert_allclose(f[-1, :3, 2], [1, 0, 0], atol=1e-12)


def test_panda_zero_pose_matches_franka_documentation():
    arm = panda()
    f = forward_kinematics(arm, np.zeros(7))[0]
    flange = f[-1] @ np.linalg.inv(arm.tool)
    np.testing.assert_allclose(flange[:3, 3], [0.088, 0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-12)
    np.testing.assert_allclose(flange[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    # the tool centre point lies 0.1034 m further along the (downward) flange axis
    np.testing.assert_allclose(f[-1, :3, 3], [0.088, 0, 0.926 - 0.1034], atol=1e-12)


def test_panda_first_joint_turns_about_vertical():
    q = np.zeros(7)
    q[0] = np.pi / 2
    f = forward_kinematics(panda(), q)[0]
    np.testing.assert_allclose(f[-1, :3, 3], [0, 0.088, 0.926 - 0.1034], atol=1e-12)


def test_two_link_planar_arm_in_both_conventions():
    """The same planar 2R arm (links 0.3 and 0.2) written in standard and in modified DH."""
    spheres = {"sphere_frames": [3], "sphere_centers": [[0, 0, 0]], "sphere_radii": [0.01]}
    std = Arm("std", [[0.3, 0, 0, 0], [0.2, 0, 0, 0]], "standard", [-3, -3], [3, 3], **spheres)
    mod = Arm(
        "mod", [[0, 0, 0, 0], [0.3, 0, 0, 0]], "modified", [-3, -3], [3, 3],
        flange=[0.2, 0, 0, 0], **spheres,
    )  # fmt: skip
    q = np.array([[0.4, -1.1], [1.0, 0.5]])
    expect = np.stack(
        [
            0.3 * np.cos(q[:, 0]) + 0.2 * np.cos(q.sum(1)),
            0.3 * np.sin(q[:, 0]) + 0.2 * np.sin(q.sum(1)),
        ],
        axis=1,
    )
    for arm in (std, mod):
        np.testing.assert_allclose(forward_kinematics(arm, q)[:, -1, :2, 3], expect, atol=1e-12)


# ------------------------------------------------------------------------ product of exponentials


def _twist_matrix(axis: np.ndarray, point: np.ndarray) -> np.ndarray:
    w = axis
    v = -np.cross(w, point)
    m = np.zeros((4, 4))
    m[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    m[:3, 3] = v
    return m


def _poe_frames(arm: Arm, q: np.ndarray) -> np.ndarray:
    """FK by Brockett's product of exponentials, with screw axes read off the zero pose."""
    n = arm.n_joints
    zero = forward_kinematics(arm, np.zeros(n))[0]
    frames_before = np.concatenate([arm.base[None], zero[:-1]])
    axis_frames = frames_before[:n] if arm.convention == "standard" else zero[:n]
    twists = [_twist_matrix(a[:3, 2], a[:3, 3]) for a in axis_frames]
    out = np.empty((n + 1, 4, 4))
    g = np.eye(4)
    for k in range(n):
        g = g @ scipy.linalg.expm(twists[k] * q[k])
        out[k] = g @ zero[k]
    out[n] = g @ zero[n]
    return out


@pytest.mark.parametrize("name", ["wam", "panda"])
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_fk_agrees_with_product_of_exponentials(name, seed):
    arm = ARMS[name]
    q = _random_q(arm, seed, 1)[0]
    np.testing.assert_allclose(forward_kinematics(arm, q)[0], _poe_frames(arm, q), atol=1e-10)


@pytest.mark.parametrize("name", ["wam", "panda"])
def test_fk_frames_are_rigid_and_batched(name):
    arm = ARMS[name]
    q = _random_q(arm, 1, 500)
    f = forward_kinematics(arm, q)
    assert f.shape == (500, 8, 4, 4)
    rot = f[..., :3, :3]
    np.testing.assert_allclose(
        rot @ rot.transpose(0, 1, 3, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    np.testing.assert_allclose(f[7:9], forward_kinematics(arm, q[7:9]), atol=0)


def test_dh_transforms_are_rigid():
    rows = np.random.default_rng(3).normal(size=(5, 4))
    for conv in ("standard", "modified"):
        t = dh_transforms(rows, np.random.default_rng(4).normal(size=(3, 5)), conv)
        np.testing.assert_allclose(np.linalg.det(t[..., :3, :3]), 1.0, atol=1e-12)


@pytest.mark.parametrize("name", ["wam", "panda"])
def test_jacobian_matches_finite_differences(name):
    arm = ARMS[name]
    q = _random_q(arm, 5, 3)
    jac, frames = jacobian(arm, q)
    h = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        fp, fm = forward_kinematics(arm, q + dq), forward_kinematics(arm, q - dq)
        dp = (fp[:, -1, :3, 3] - fm[:, -1, :3, 3]) / (2 * h)
        np.testing.assert_allclose(jac[:, :3, j], dp, atol=1e-7)
        # angular velocity from dR R^T
        drot = (fp[:, -1, :3, :3] - fm[:, -1, :3, :3]) / (2 * h)
        omega_hat = drot @ frames[:, -1, :3, :3].transpose(0, 2, 1)
        omega = np.stack([omega_hat[:, 2, 1], omega_hat[:, 0, 2], omega_hat[:, 1, 0]], axis=1)
        np.testing.assert_allclose(jac[:, 3:, j], omega, atol=1e-7)


# -------------------------------------------------------------------------------------------- IK


@pytest.mark.parametrize("name", ["wam", "panda"])
def test_ik_round_trip_position(name):
    arm = ARMS[name]
    q_true = _random_q(arm, 11, 20)
    target = forward_kinematics(arm, q_true)[:, -1, :3, 3]
    res = inverse_kinematics(arm, target, rng=np.random.default_rng(0))
    assert res.success.all()
    reached = forward_kinematics(arm, res.q)[:, -1, :3, 3]
    np.testing.assert_allclose(reached, target, atol=1e-4)
    assert np.all((res.q >= arm.lower) & (res.q <= arm.upper))


@pytest.mark.parametrize("name", ["wam", "panda"])
def test_ik_round_trip_position_and_axis(name):
    arm = ARMS[name]
    q_true = _random_q(arm, 12, 10)
    f = forward_kinematics(arm, q_true)
    target, axes = f[:, -1, :3, 3], f[:, -1, :3, :3] @ arm.tool_axis
    res = inverse_kinematics(arm, target, axes=axes, rng=np.random.default_rng(1))
    assert res.success.all()
    g = forward_kinematics(arm, res.q)
    np.testing.assert_allclose(g[:, -1, :3, 3], target, atol=1e-4)
    cos = np.sum((g[:, -1, :3, :3] @ arm.tool_axis) * axes, axis=1)
    assert np.all(np.arccos(np.clip(cos, -1, 1)) < 1e-3)


@pytest.mark.parametrize("name", ["wam", "panda"])
def test_ik_round_trip_full_pose(name):
    arm = ARMS[name]
    q_true = _random_q(arm, 13, 10)
    f = forward_kinematics(arm, q_true)
    # uniform samples include poses next to the joint limits, where the clipped steps converge slowly
    res = inverse_kinematics(
        arm, f[:, -1, :3, 3], rotations=f[:, -1, :3, :3], rng=np.random.default_rng(2),
        max_iter=400, n_restarts=16,
    )  # fmt: skip
    assert res.success.all()
    np.testing.assert_allclose(forward_kinematics(arm, res.q)[:, -1], f[:, -1], atol=2e-3)


def test_ik_unreachable_target_fails_and_can_raise():
    arm = wam()
    res = inverse_kinematics(arm, [3.0, 0, 0], n_restarts=1, max_iter=30)
    assert not res.success[0] and res.position_error[0] > 1.5
    with pytest.raises(ConvergenceError, match="out of reach"):
        inverse_kinematics(arm, [3.0, 0, 0], n_restarts=1, max_iter=30, raise_on_failure=True)


# ---------------------------------------------------------------------------------- bad input


def _arm_kwargs(**over):
    kw = {
        "name": "user",
        "dh": np.zeros((3, 4)),
        "convention": "standard",
        "lower": -np.ones(3),
        "upper": np.ones(3),
        "sphere_frames": np.array([4]),
        "sphere_centers": np.zeros((1, 3)),
        "sphere_radii": np.array([0.05]),
    }
    kw.update(over)
    return kw


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"dh": np.zeros((3, 3))}, r"'dh' table .* shape \(n_joints, 4\).*got shape \(3, 3\)"),
        ({"dh": np.zeros(12)}, r"got shape \(12,\)"),
        ({"dh": np.full((3, 4), np.nan)}, "NaN or inf"),
        ({"convention": "craig"}, "must be one of 'standard', 'modified'"),
        ({"lower": np.zeros(2)}, r"'lower' .* shape \(3,\)"),
        ({"upper": -np.ones(3) * 2}, "lower limit .* >= upper limit"),
        ({"sphere_frames": np.array([9])}, r"must lie in 0\.\.4"),
        ({"sphere_frames": np.array([0.5])}, "integer array"),
        ({"sphere_radii": np.array([-0.1])}, "radius .* must be > 0"),
        ({"sphere_centers": np.zeros((2, 3))}, r"'sphere_centers' .* shape \(1, 3\)"),
        ({"sphere_frames": np.array([1])}, "no sphere on frames >= ee_spheres_from"),
        ({"elbow_frame": 7}, "elbow_frame"),
        ({"tool_axis": np.array([0, 0, 2.0])}, "unit vector"),
        ({"tool": np.ones((4, 4))}, "rigid 4x4 transform"),
        ({"sphere_groups": np.array([1, 2])}, "sphere_groups"),
    ],
)
def test_arm_rejects_bad_definitions(over, match):
    with pytest.raises(InvalidParameterError, match=match):
        Arm(**_arm_kwargs(**over))


def test_user_arm_is_frozen_and_read_only():
    arm = Arm(**_arm_kwargs())
    with pytest.raises(AttributeError):
        arm.name = "x"
    with pytest.raises(ValueError, match="read-only"):
        arm.dh[0, 0] = 1.0


def test_configuration_checks_name_the_problem():
    arm = wam()
    with pytest.raises(InvalidParameterError, match=r"start .* shape \(7,\) or \(B, 7\).*\(6,\)"):
        arm.check_configurations(np.zeros(6), "start")
    with pytest.raises(InvalidParameterError, match="NaN or inf"):
        arm.check_configurations(np.full(7, np.nan), "goal")
    q = np.zeros(7)
    q[3] = 3.5
    with pytest.raises(InvalidParameterError, match=r"joint 3 .* 3\.5000 rad, outside its limits"):
        arm.check_configurations(q, "goal")
    with pytest.raises(InvalidParameterError, match="shape"):
        forward_kinematics(arm, np.zeros((2, 3, 7)))
    with pytest.raises(InvalidParameterError, match="positions must be"):
        inverse_kinematics(arm, [1.0, 2.0])
    with pytest.raises(InvalidParameterError, match="axes must be"):
        inverse_kinematics(arm, [0.5, 0, 0.5], axes=[0, 0, 0])
    with pytest.raises(InvalidParameterError, match="at most one of axes and rotations"):
        inverse_kinematics(arm, [0.5, 0, 0.5], axes=[0, 0, 1], rotations=np.eye(3))
    with pytest.raises(InvalidParameterError, match="orthonormal"):
        inverse_kinematics(arm, [0.5, 0, 0.5], rotations=np.ones((3, 3)))
    with pytest.raises(InvalidParameterError, match="'max_iter' parameter of inverse_kinematics"):
        inverse_kinematics(arm, [0.5, 0, 0.5], max_iter=0)
