"""IK prefers natural postures: posture_cost and inverse_kinematics(prefer_natural=True)."""

from __future__ import annotations

import numpy as np
import pytest

from hioc.worlds.arm.ik import inverse_kinematics, posture_cost
from hioc.worlds.arm.kinematics import Arm, forward_kinematics
from hioc.worlds.arm.tasks import make_task_scene

A1, A2 = 0.3, 0.25


@pytest.fixture(scope="module")
def arm():
    """Yaw joint at the shoulder, then two links in a vertical plane (elbow = frame 2)."""
    return Arm(
        "yaw-two-link",
        dh=[[0.0, np.pi / 2, 0.0, 0.0], [A1, 0.0, 0.0, 0.0], [A2, 0.0, 0.0, 0.0]],
        convention="standard",
        lower=[-3.0, -3.0, -3.0],
        upper=[3.0, 3.0, 3.0],
        sphere_frames=[3],
        sphere_centers=[[0.0, 0.0, 0.0]],
        sphere_radii=[0.02],
        elbow_frame=2,
    )


def _elbow_terms(arm, q):
    """Elbow-below-the-line and elbow-behind, recomputed from the frames (independent of the code)."""
    f = forward_kinematics(arm, q)
    out = []
    for fr in f:
        s, e, h = fr[0, :3, 3], fr[arm.elbow_frame - 1, :3, 3], fr[-1, :3, 3]
        t = np.clip(np.dot(e - s, h - s) / np.dot(h - s, h - s), 0, 1)
        line = s + t * (h - s)
        d = (h - s)[:2] / np.linalg.norm((h - s)[:2])
        out.append((line[2] - e[2], -np.dot((e - s)[:2], d)))
    return np.array(out)


def _analytic(target, up):
    """Closed-form IK of the test arm: yaw towards the target, elbow up or down."""
    x, y, z = target
    yaw = np.arctan2(y, x)
    r = np.hypot(x, y)
    c3 = (r * r + z * z - A1 * A1 - A2 * A2) / (2 * A1 * A2)
    q3 = -np.arccos(c3) if up else np.arccos(c3)
    q2 = np.arctan2(z, r) - np.arctan2(A2 * np.sin(q3), A1 + A2 * np.cos(q3))
    return np.array([yaw, q2, q3])


def test_posture_cost_terms(arm):
    target = np.array([0.3, 0.1, 0.05])
    up, down = _analytic(target, True), _analytic(target, False)
    fk = forward_kinematics(arm, np.stack([up, down]))[:, -1, :3, 3]
    np.testing.assert_allclose(fk, [target, target], atol=1e-12)  # both reach the target
    below, behind = _elbow_terms(arm, np.stack([up, down])).T
    assert below[0] < 0 < below[1]  # elbow above the line (up), below it (down)
    assert behind[0] < 0 and behind[1] < 0  # neither behind the shoulder
    cost = posture_cost(arm, np.stack([up, down]))
    limits = np.mean((np.stack([up, down]) / 3.0) ** 2, axis=1)
    # up: only the joint-limit term; down: plus its elbow drop over the upper-arm length A1.
    np.testing.assert_allclose(cost, limits + np.array([0.0, below[1] / A1]), rtol=1e-10)
    # Stretched straight out at the middle of every range: elbow on the line, cost 0.
    assert posture_cost(arm, np.zeros(3))[0] == pytest.approx(0.0, abs=1e-15)


def test_ik_prefers_the_natural_one_of_several_valid_solutions(arm):
    target = np.array([0.3, 0.1, 0.05])
    down = _analytic(target, False)
    # Several valid solutions exist: elbow up and down, and reaching over the back (yaw + pi).
    seeds = np.random.default_rng(1).uniform(arm.lower, arm.upper, size=(64, 3))
    many = inverse_kinematics(arm, np.tile(target, (64, 1)), q0=seeds, n_restarts=0)
    valid = many.q[many.success]
    terms = _elbow_terms(arm, valid)
    assert len(valid) >= 10 and (terms[:, 0] > 0.01).any() and (terms[:, 0] < -0.01).any()
    # Started at the elbow-down solution, plain IK keeps it; prefer_natural keeps looking.
    plain = inverse_kinematics(arm, target, q0=down, n_restarts=20)
    np.testing.assert_allclose(plain.q[0], down, atol=1e-6)
    nat = inverse_kinematics(
        arm, target, q0=down, n_restarts=20, prefer_natural=True, rng=np.random.default_rng(2)
    )
    assert nat.success[0]
    chosen = posture_cost(arm, nat.q)[0]
    assert chosen < posture_cost(arm, down)[0]
    # It is the most natural of the valid solutions: none of the 64 is clearly better.
    assert chosen <= posture_cost(arm, valid).min() + 0.02
    below, behind = _elbow_terms(arm, nat.q)[0]
    assert below <= 1e-9 and behind <= 1e-9  # elbow up and towards the hand


def test_panda_approach_left_goal_has_the_elbow_up_and_in_front():
    """Issue 11's scene: the goal pose put the elbow behind and below the shoulder."""
    ts = make_task_scene("approach_left", "panda", seed=0)
    below, behind = _elbow_terms(ts.arm, ts.goal[None, :])[0]
    assert below <= 0 and behind <= 0
