"""Covariant trajectory optimisation: metric, smoothness, update, limits, CHOMP, LTO gradients."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hioc.errors import InvalidParameterError
from hioc.trajopt import (
    CHOMP_DURATION,
    DEFAULT_DURATION,
    AccelerationMetric,
    SphereObstacleCost,
    box_distance_gradients,
    chomp,
    chomp_penalty,
    covariant_descent,
    full_trajectory,
    smooth_perturbations,
    sphere_jacobians,
    straight_line,
)
from hioc.worlds.arm.distance import point_box_distances
from hioc.worlds.arm.kinematics import Arm
from hioc.worlds.arm.robots import wam


def dense_k(n: int) -> np.ndarray:
    """The (n, n) second-difference matrix of rows (1, -2, 1)."""
    return -2 * np.eye(n) + np.eye(n, k=1) + np.eye(n, k=-1)


def dense_smoothness(xi: np.ndarray, s: np.ndarray, g: np.ndarray, T: float) -> float:
    """(dt/2) sum ||second differences / dt^2||^2 over the padded trajectory, by dense algebra."""
    n = xi.shape[0]
    dt = T / (n + 1)
    e = np.zeros_like(xi)
    e[0] += s
    e[-1] += g
    acc = (dense_k(n) @ xi + e) / dt**2
    return 0.5 * dt * float(np.sum(acc**2))


@pytest.mark.parametrize("n", [1, 2, 3, 7, 40])
@pytest.mark.parametrize("T", [1.0, 5.0])
def test_metric_is_kt_k_over_dt_cubed(n, T):
    m = AccelerationMetric(n, T)
    k = dense_k(n)
    np.testing.assert_allclose(m.dense(), k.T @ k * ((n + 1) / T) ** 3, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(m.dense()) > 0)


@pytest.mark.parametrize("n", [1, 2, 5, 30])
def test_banded_apply_and_solve_match_dense(n, rng):
    m = AccelerationMetric(n)
    a = m.dense()
    x = rng.normal(size=(3, n, 4))
    np.testing.assert_allclose(m.apply(x), np.einsum("ij,bjd->bid", a, x), rtol=1e-10, atol=1e-6)
    sol = m.solve(x)
    for b in range(3):
        np.testing.assert_allclose(sol[b], np.linalg.solve(a, x[b]), rtol=1e-8, atol=1e-14)


def test_smoothness_cost_and_gradient_match_dense_and_finite_differences(rng):
    n, d, T = 9, 3, 2.0
    m = AccelerationMetric(n, T)
    xi = rng.normal(size=(2, n, d))
    s, g = rng.normal(size=d), rng.normal(size=d)
    value, grad = m.smoothness(xi, s, g)
    for b in range(2):
        assert value[b] == pytest.approx(dense_smoothness(xi[b], s, g, T), rel=1e-12)
    # The gradient is A xi + b: affine, with Hessian A.
    e = np.zeros((n, d))
    e[0], e[-1] = s, g
    dense_grad = dense_k(n).T @ (dense_k(n) @ xi[0] + e) * ((n + 1) / T) ** 3
    np.testing.assert_allclose(grad[0], dense_grad, rtol=1e-10)
    np.testing.assert_allclose(
        grad[0] - m.smoothness(np.zeros_like(xi), s, g)[1][0], m.apply(xi)[0], rtol=1e-10
    )
    h = 1e-6
    fd = np.zeros((n, d))
    for i in range(n):
        for j in range(d):
            dx = np.zeros_like(xi)
            dx[0, i, j] = h
            fd[i, j] = (m.smoothness(xi + dx, s, g)[0][0] - m.smoothness(xi - dx, s, g)[0][0]) / (
                2 * h
            )
    np.testing.assert_allclose(fd, grad[0], rtol=1e-5, atol=1e-3)


def test_straight_line_has_zero_smoothness_cost():
    s, g = np.array([0.1, -0.4]), np.array([1.0, 0.3])
    xi = straight_line(s, g, 20)
    value, grad = AccelerationMetric(20).smoothness(xi, s, g)
    assert value[0] == pytest.approx(0.0, abs=1e-18)
    np.testing.assert_allclose(grad, 0.0, atol=1e-7)
    full = full_trajectory(xi, s, g)
    steps = np.diff(full, axis=1)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[:, :1], steps.shape), atol=1e-14)


def test_unit_step_of_smoothness_alone_reaches_the_straight_line(rng):
    s, g = rng.normal(size=3), rng.normal(size=3)
    xi0 = straight_line(s, g, 15) + rng.normal(size=(1, 15, 3))
    res = covariant_descent(xi0, s, g, None, eta=1.0, step=1.0, n_iterations=1)
    np.testing.assert_allclose(res.trajectories, straight_line(s, g, 15), atol=1e-9)
    assert res.objective[-1, 0] == pytest.approx(0.0, abs=1e-12)


class Quadratic:
    """Per-waypoint cost 0.5 (q - c)^T diag(w) (q - c) + sum sin(3 q) (smooth, non-convex)."""

    def __init__(self, center, w):
        self.center, self.w = center, w

    def __call__(self, q):
        r = q - self.center
        return np.sum(0.5 * self.w * r**2 + np.sin(3 * q), axis=-1), self.w * r + 3 * np.cos(3 * q)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(3, 30),
    d=st.integers(1, 7),
    eta=st.floats(0.5, 10.0),
)
def test_covariant_descent_decreases_monotonically_at_small_steps(seed, n, d, eta):
    rng = np.random.default_rng(seed)
    s, g = rng.normal(size=d), rng.normal(size=d)
    xi0 = straight_line(s, g, n) + 0.3 * rng.normal(size=(2, n, d))
    cost = Quadratic(rng.normal(size=d), rng.uniform(0.1, 2.0, size=d))
    # Lipschitz bound of the A-preconditioned gradient: eta + (w_max + 9) ||A^-1||.
    a_inv = 1.0 / np.linalg.eigvalsh(AccelerationMetric(n, DEFAULT_DURATION).dense())[0]
    step = 0.5 / (eta + (cost.w.max() + 9.0) * a_inv)
    res = covariant_descent(xi0, s, g, cost, eta=eta, step=step, n_iterations=30)
    assert np.all(np.diff(res.objective, axis=0) <= 1e-9 * (1 + np.abs(res.objective[:-1])))
    assert np.all(res.objective[-1] < res.objective[0])


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), step=st.floats(0.01, 5.0))
def test_joint_limits_are_never_violated(seed, step):
    rng = np.random.default_rng(seed)
    d, n = 4, 12
    lo, hi = -0.5 * np.ones(d), 0.5 * np.ones(d)
    s, g = rng.uniform(lo, hi), rng.uniform(lo, hi)
    xi0 = np.clip(straight_line(s, g, n) + 0.2 * rng.normal(size=(3, n, d)), lo, hi)
    cost = Quadratic(rng.normal(0, 3, size=d), np.ones(d))  # pulls far outside the limits
    seen = []
    covariant_descent(
        xi0,
        s,
        g,
        cost,
        step=step,
        n_iterations=15,
        lower=lo,
        upper=hi,
        callback=lambda _, x: seen.append(x.copy()),
    )
    allq = np.stack(seen)
    assert np.all(allq >= lo) and np.all(allq <= hi)


def test_bad_inputs_raise_named_errors():
    with pytest.raises(InvalidParameterError, match="limits"):
        covariant_descent(
            np.ones((1, 4, 2)), [0, 0], [0, 0], None, lower=[-0.5] * 2, upper=[0.5] * 2
        )
    with pytest.raises(InvalidParameterError, match="start"):
        covariant_descent(np.zeros((1, 4, 2)), [0, 0, 0], [0, 0], None)
    with pytest.raises(InvalidParameterError, match="step"):
        covariant_descent(np.zeros((1, 4, 2)), [0, 0], [0, 0], None, step=-1.0)


# ------------------------------------------------------------------------------------------ CHOMP


def test_chomp_penalty_is_c1_and_matches_its_derivative():
    eps = 0.1
    d = np.linspace(-0.3, 0.3, 601)
    _, dc = chomp_penalty(d, eps)
    h = 1e-7
    fd = (chomp_penalty(d + h, eps)[0] - chomp_penalty(d - h, eps)[0]) / (2 * h)
    np.testing.assert_allclose(fd, dc, atol=1e-5)
    for x in (0.0, eps):  # continuous value and slope at the joins
        lo, hi = chomp_penalty(np.array([x - 1e-9, x + 1e-9]), eps)
        assert abs(lo[0] - lo[1]) < 1e-8 and abs(hi[0] - hi[1]) < 1e-7


def test_box_distance_gradient_matches_finite_differences(rng):
    yaw = 0.7
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    c, h, r = np.array([[0.2, -0.1, 0.3]]), np.array([[0.1, 0.2, 0.05]]), rot[None]
    pts = c + rng.uniform(-0.4, 0.4, size=(200, 3))
    grad = box_distance_gradients(pts, c, h, r)[:, 0]
    eps = 1e-6
    fd = np.stack(
        [
            (
                point_box_distances(pts + eps * e, c, h, r)
                - point_box_distances(pts - eps * e, c, h, r)
            )[:, 0]
            / (2 * eps)
            for e in np.eye(3)
        ],
        axis=1,
    )
    np.testing.assert_allclose(grad, fd, atol=1e-5)


def test_sphere_jacobians_match_finite_differences(rng):
    arm = wam()
    q = rng.uniform(arm.lower, arm.upper, size=(3, arm.n_joints)) * 0.8
    _, jac = sphere_jacobians(arm, q)
    h = 1e-6
    for j in range(arm.n_joints):
        dq = np.zeros_like(q)
        dq[:, j] = h
        fd = (sphere_jacobians(arm, q + dq)[0] - sphere_jacobians(arm, q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(jac[..., j], fd, atol=1e-7)


def planar_arm() -> Arm:
    """Two links (0.3 m, 0.2 m) in the plane z = 0.5, one sphere on the elbow and one at the tip."""
    base = np.eye(4)
    base[2, 3] = 0.5
    return Arm(
        "planar",
        dh=[[0.3, 0, 0, 0], [0.2, 0, 0, 0]],
        convention="standard",
        lower=[-3, -3],
        upper=[3, 3],
        sphere_frames=[1, 3],
        sphere_centers=[[0, 0, 0], [0, 0, 0]],
        sphere_radii=[0.02, 0.02],
        base=base,
    )


def test_obstacle_cost_gradient_matches_finite_differences(rng):
    arm = wam()
    box = (np.array([[0.5, 0.0, 0.4]]), np.array([[0.1, 0.2, 0.15]]), np.eye(3)[None])
    cost = SphereObstacleCost(arm, *box, threshold=0.1)
    q = rng.uniform(arm.lower, arm.upper, size=(2, 3, arm.n_joints)) * 0.5
    value, grad = cost(q)
    assert np.any(value > 0)
    h = 1e-6
    for j in range(arm.n_joints):
        dq = np.zeros_like(q)
        dq[..., j] = h
        fd = (cost(q + dq)[0] - cost(q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(grad[..., j], fd, rtol=1e-4, atol=1e-4)


def test_chomp_pushes_a_trajectory_out_of_a_box():
    arm = planar_arm()
    start, goal = np.array([-0.9, 1.0]), np.array([0.9, 1.0])
    # The tip sweeps an arc about the base (elbow bent by 1 rad, away from the stretched
    # singularity); a box sits across it mid-way, a little off its centre line.
    tip = np.array([0.3 + 0.2 * np.cos(1.0), 0.2 * np.sin(1.0), 0.5])
    box = (tip[None] + [0.01, 0.005, 0.0], np.array([[0.04, 0.04, 0.04]]), np.eye(3)[None])
    cost = SphereObstacleCost(arm, *box, threshold=0.1)
    xi0 = straight_line(start, goal, 40)
    before = cost.distances(xi0[0])
    assert before.min() < 0  # the straight line goes through the box
    res = covariant_descent(  # paper 002's CHOMP settings
        xi0,
        start,
        goal,
        cost,
        duration=CHOMP_DURATION,
        eta=1.0,
        step=0.005,
        n_iterations=200,
        lower=arm.lower,
        upper=arm.upper,
    )
    after = cost.distances(res.trajectories[0])
    assert after.min() > 0
    assert res.objective[-1, 0] < res.objective[0, 0]


def test_smooth_perturbations_have_covariance_a_inverse(rng):
    n, d = 12, 2
    s, g = np.zeros(d), np.ones(d)
    x = smooth_perturbations(s, g, n, 20000, scale=0.3, rng=rng)
    dev = (x - straight_line(s, g, n))[..., 0]  # (N, n), joint 0
    cov = dev.T @ dev / dev.shape[0]
    a_inv = np.linalg.inv(AccelerationMetric(n).dense())
    a_inv *= 0.3**2 / a_inv.diagonal().max()
    np.testing.assert_allclose(cov, a_inv, atol=0.05 * 0.3**2)
    lo, hi = -0.1 * np.ones(d), 1.05 * np.ones(d)
    clipped = smooth_perturbations(s, g, n, 50, scale=0.5, rng=rng, lower=lo, upper=hi)
    assert np.all(clipped >= lo) and np.all(clipped <= hi)


def test_chomp_on_a_wam_scene_clears_a_box_on_the_straight_line():
    from hioc.worlds.arm.scene import Box
    from hioc.worlds.arm.tasks import make_task_scene

    ts = make_task_scene("move_can", "wam", seed=3, n_obstacles=0)
    arm = ts.arm
    xi0 = straight_line(ts.start, ts.goal, 60)
    from hioc.worlds.arm.kinematics import forward_kinematics

    mid = forward_kinematics(arm, xi0[0, 30])[0, -1, :3, 3]
    box = Box(mid + np.array([0.0, 0.0, 0.02]), [0.12, 0.12, 0.12], name="block")
    scene = ts.scene.with_objects((*ts.scene.objects, box), target=ts.scene.target)
    cost = SphereObstacleCost.from_scene(scene)
    assert cost.distances(xi0[0]).min() < 0
    res = chomp(scene, xi0, ts.start, ts.goal)
    after = cost.distances(res.trajectories[0])
    assert after.min() > 0  # every sphere of every waypoint clears the box and the table


# -------------------------------------------------------------------------------------------- LTO


@pytest.fixture(scope="module")
def laptop_cost():
    from hioc.trajopt import LearnedCost
    from hioc.worlds.arm.tasks import make_task_scene

    ts = make_task_scene("laptop", "wam", seed=1, n_obstacles=2)
    d = sum(g.n_bins for g in __import__("hioc").worlds.arm.features.DEFAULT_GROUPS)
    w = np.random.default_rng(7).uniform(0.0, 1.0, size=d)
    return ts, LearnedCost(ts.scene, w, ts.start, upright=ts.upright)


@settings(max_examples=30, deadline=None)
@given(
    x=st.lists(st.floats(-2, 2), min_size=1, max_size=20),
    width=st.floats(1e-3, 0.5),
)
def test_soft_memberships_sum_to_one_and_tend_to_the_indicator(x, width):
    from hioc.trajopt import soft_memberships

    edges = (-0.5, 0.0, 0.3, 1.0)
    xs = np.asarray(x)
    m = soft_memberships(xs, edges, width)
    np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(m >= -1e-15)
    hard = np.searchsorted(edges, xs, side="right")
    sharp = soft_memberships(xs, edges, 1e-9)
    far = np.min(np.abs(xs[:, None] - np.asarray(edges)), axis=1) > 1e-6
    np.testing.assert_allclose(sharp[far], np.eye(len(edges) + 1)[hard[far]], atol=1e-9)


def test_hard_costs_are_theta_dot_features(laptop_cost):
    ts, cost = laptop_cost
    q = straight_line(ts.start, ts.goal, 30)[0]
    np.testing.assert_allclose(cost.hard_costs(q), ts.features(q).costs(cost.weights), rtol=1e-12)
    # A vanishing blur gives back the hard cost (away from bin edges: almost surely here).
    from hioc.trajopt import LearnedCost

    sharp = LearnedCost(ts.scene, cost.weights, ts.start, upright=ts.upright, smoothing=1e-9)
    right = sharp.quantities(q)["target_dy"]
    assert np.all(np.abs(right) > 1e-6)
    np.testing.assert_allclose(sharp.smoothed_costs(q), cost.hard_costs(q), atol=1e-6)


def test_smoothed_gradient_matches_central_differences_of_the_smoothed_cost(laptop_cost):
    ts, cost = laptop_cost
    xi = smooth_perturbations(
        ts.start,
        ts.goal,
        8,
        2,
        scale=0.3,
        rng=np.random.default_rng(2),
        lower=ts.arm.lower,
        upper=ts.arm.upper,
    )
    value, grad = cost(xi)
    np.testing.assert_allclose(value.ravel(), cost.smoothed_costs(xi.reshape(-1, 7)), rtol=1e-12)
    assert np.any(np.abs(grad) > 1e-3)  # informative, unlike a finite difference of the bins
    h = 1e-6
    flat = xi.reshape(-1, 7)
    for j in range(7):
        e = np.zeros(7)
        e[j] = h
        fd = (cost.smoothed_costs(flat + e) - cost.smoothed_costs(flat - e)) / (2 * h)
        # Forward differences of step 1e-4 against central ones of 1e-6: O(h) apart, plus the kinks
        # of the min-distance quantities.
        scale = np.abs(grad).max()
        np.testing.assert_allclose(grad.reshape(-1, 7)[:, j], fd, rtol=5e-2, atol=1e-2 * scale)


def test_lto_lowers_the_cost_and_executes_the_cheapest(laptop_cost):
    from hioc.trajopt import LTO_PARAMETERS, lto

    ts, cost = laptop_cost
    xi0 = smooth_perturbations(
        ts.start,
        ts.goal,
        20,
        3,
        scale=0.2,
        rng=np.random.default_rng(0),
        lower=ts.arm.lower,
        upper=ts.arm.upper,
    )
    out = lto(cost, xi0, ts.goal, parameters="aggressive", n_iterations=15)
    assert out.best == int(np.argmin(out.costs))
    eta, _ = LTO_PARAMETERS["aggressive"]
    traj = out.refined.trajectories
    expect = eta * out.refined.smoothness[-1] + cost.hard_costs(traj.reshape(-1, 7)).reshape(
        3, 20
    ).sum(1)
    np.testing.assert_allclose(out.costs, expect, rtol=1e-12)
    assert np.all(out.refined.objective[-1] < out.refined.objective[0])
    assert out.trajectory.shape == (22, 7)
    assert np.all(traj >= ts.arm.lower) and np.all(traj <= ts.arm.upper)
