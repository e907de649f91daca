"""hioc.lqr: the soft Riccati pass against dense linear algebra, gradients against finite
differences, moments against Monte Carlo, and the waypoint LQR estimator (paper 001)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

import hioc
from hioc.estimators.lqr import WaypointLQR, demonstration_scales, waypoint_lqr_objective
from hioc.lqr import (
    WaypointDemonstration,
    WaypointLQRParams,
    WaypointProblem,
    assign_waypoint_times,
    demo_states,
    dense_trajectory_gaussian,
    finite_difference_dynamics,
    matrices_from_vector,
    n_parameters,
    trajectory_distribution,
    vector_from_matrices,
)


def _pd(rng, size, low=0.05):
    X = rng.standard_normal((size, size))
    return X @ X.T / size + low * np.eye(size)


def _params(rng, n):
    return WaypointLQRParams(_pd(rng, 4 * n + 1), _pd(rng, 3 * n), _pd(rng, 3 * n))


def _problem(rng, n, T, k, dt=1.0):
    start, goal = rng.standard_normal(n), rng.standard_normal(n)
    wp = rng.standard_normal((k, n))
    return WaypointProblem(start, goal, wp, assign_waypoint_times(wp, start, goal, T), T, dt)


def test_dynamics_are_the_backward_finite_differences():
    rng = np.random.default_rng(0)
    n, T, dt = 3, 7, 0.1
    problem = WaypointProblem(np.zeros(n), np.ones(n), np.zeros((0, n)), [], T, dt)
    traj = np.vstack([problem.start, rng.standard_normal((T, n))])
    S = demo_states(problem, traj)
    A, B = finite_difference_dynamics(n, dt)
    for t in range(T):
        np.testing.assert_allclose(S[t + 1], A @ S[t] + B @ traj[t + 1], atol=1e-10)
    vel = (traj[2] - traj[1]) / dt
    np.testing.assert_allclose(S[2, n : 2 * n], vel)
    np.testing.assert_allclose(S[2, 2 * n : 3 * n], (vel - traj[1] / dt) / dt)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 2),
    T=st.integers(1, 6),
    k=st.integers(0, 3),
    dt=st.sampled_from([0.2, 1.0]),
)
def test_riccati_equals_the_dense_gaussian(seed, n, T, k, dt):
    """Mean, full covariance and log Z of the soft Riccati pass = the dense exp(-E) over the
    stacked trajectory; log_prob = the Gaussian log-density of scipy (so log Z is right)."""
    rng = np.random.default_rng(seed)
    k = min(k, T - 1)
    params, problem = _params(rng, n), _problem(rng, n, T, k, dt)
    g = trajectory_distribution(params, problem)
    ref = dense_trajectory_gaussian(params, problem)
    scale = max(1.0, np.abs(ref.cov).max())
    np.testing.assert_allclose(g.mean, ref.mean, atol=1e-8 * max(1.0, np.abs(ref.mean).max()))
    np.testing.assert_allclose(g.joint_cov()[n:, n:], ref.cov, atol=1e-9 * scale)
    np.testing.assert_allclose(g.marginal_cov[1:], [ref.cov[t * n : (t + 1) * n, t * n : (t + 1) * n] for t in range(T)], atol=1e-9 * scale)  # fmt: skip
    assert g.log_normalizer == pytest.approx(ref.log_normalizer, rel=1e-9, abs=1e-8)
    x = g.sample(2, rng)
    logpdf = multivariate_normal(ref.mean[1:].ravel(), ref.cov).logpdf(x[:, 1:].reshape(2, -1))
    np.testing.assert_allclose(g.log_prob(x), logpdf, rtol=1e-8, atol=1e-7)


def test_expected_statistics_are_the_dense_second_moments():
    """The forward pass's E[sum_t x_t x_t^T] (x_t = [phi_{t+1}; s_t]), E[waypoint deviations^2]
    and E[final deviation^2] = the second moments of these affine functions of the trajectory
    under the dense Gaussian: f(v) = f0 + R v gives E[f f^T] = f(mu) f(mu)^T + R Cov R^T."""
    rng = np.random.default_rng(1)
    n, T = 2, 5
    params, problem = _params(rng, n), _problem(rng, n, T, 2)
    ref = dense_trajectory_gaussian(params, problem)
    got = trajectory_distribution(params, problem).expected_statistics()

    def features(v):
        S = demo_states(problem, np.vstack([problem.start, v.reshape(T, n)]))
        x = np.hstack([S[1:, :n], S[:-1]])
        dev_w = [
            problem.deviation(w) @ S[t]
            for t, w in zip(problem.times, problem.waypoints, strict=True)
        ]
        return x, np.array(dev_w), problem.deviation(problem.goal) @ S[-1]

    mu, base = ref.mean[1:].ravel(), features(np.zeros(T * n))
    at_mu = features(mu)
    for part, E in enumerate(got):
        rows = at_mu[part].reshape(-1, E.shape[0])
        want = rows.T @ rows
        R = np.stack([features(e)[part] - base[part] for e in np.eye(T * n)], axis=-1)
        R = R.reshape(-1, E.shape[0], T * n)
        want += np.einsum("kia,ab,kjb->ij", R, ref.cov, R)
        np.testing.assert_allclose(E, want, rtol=1e-8, atol=1e-8 * np.abs(want).max())


@pytest.mark.parametrize("structure", ["full", "diagonal"])
def test_gradient_equals_finite_differences_of_the_log_likelihood(structure):
    rng = np.random.default_rng(2)
    n, T = 2, 8
    true = _params(rng, n)
    demos = []
    for _ in range(3):
        problem = _problem(rng, n, T, 2, dt=0.5)
        demos += [WaypointDemonstration(problem, x) for x in trajectory_distribution(true, problem).sample(2, rng)]  # fmt: skip
    scales = demonstration_scales(demos)
    w = 0.3 * rng.standard_normal(n_parameters(n, structure))
    loss, grad = waypoint_lqr_objective(w, demos, structure=structure, scales=scales, l2=0.1)
    for i in rng.choice(w.size, 12, replace=False):
        e = np.zeros_like(w)
        e[i] = 1e-6
        up = waypoint_lqr_objective(w + e, demos, structure=structure, scales=scales, l2=0.1)[0]
        down = waypoint_lqr_objective(w - e, demos, structure=structure, scales=scales, l2=0.1)[0]
        assert grad[i] == pytest.approx((up - down) / 2e-6, rel=1e-5, abs=1e-6)
    # the loss is the mean negative log-likelihood (+ the L2 term)
    params = matrices_from_vector(w, n, structure, scales)
    ll = [trajectory_distribution(params, d.problem).log_prob(d.trajectory) for d in demos]
    assert loss == pytest.approx(-np.mean(ll) + 0.05 * w @ w, rel=1e-10)


def test_moments_equal_monte_carlo_of_the_sampler():
    """20,000 samples: every mean entry within 5 standard errors (sigma / sqrt(m)); every
    covariance entry within 5 standard errors of a sample covariance,
    sqrt((S_ii S_jj + S_ij^2) / m)."""
    rng = np.random.default_rng(3)
    n, T, m = 2, 6, 20_000
    params, problem = _params(rng, n), _problem(rng, n, T, 2, dt=0.5)
    g = trajectory_distribution(params, problem)
    x = g.sample(m, rng)[:, 1:].reshape(m, -1)
    mean, cov = g.mean[1:].ravel(), g.joint_cov()[n:, n:]
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(x.mean(0) - mean) <= 5 * sd / np.sqrt(m))
    se = np.sqrt((np.outer(sd**2, sd**2) + cov**2) / m)
    assert np.all(np.abs(np.cov(x.T) - cov) <= 5 * se)
    np.testing.assert_array_equal(
        g.sample(3, np.random.default_rng(7)), g.sample(3, np.random.default_rng(7))
    )


def test_improper_cost_raises_a_typed_error():
    rng = np.random.default_rng(4)
    n = 2
    params = _params(rng, n)
    theta = params.theta.copy()
    theta[:n, :n] -= 50.0 * np.eye(n)
    bad = WaypointLQRParams(theta, params.theta_w, params.theta_f)
    problem = _problem(rng, n, 5, 1)
    with pytest.raises(hioc.ImproperDistributionError, match=r"step t=4 .*positive definite"):
        trajectory_distribution(bad, problem)
    with pytest.raises(hioc.ImproperDistributionError):
        dense_trajectory_gaussian(bad, problem)
    assert issubclass(hioc.ImproperDistributionError, hioc.InvalidParameterError)


def test_singular_action_block_is_proper_when_the_dynamics_make_it_so():
    """Theta with a zero action block is still proper: the acceleration cost of the next step
    makes every G_aa positive definite; the result equals the dense Gaussian."""
    n, T = 1, 6
    theta = np.zeros((5, 5))
    theta[3, 3] = 1.0  # acceleration only
    params = WaypointLQRParams(theta, np.eye(3), np.eye(3))
    problem = WaypointProblem([0.0], [1.0], [[0.5]], [3], T)
    g = trajectory_distribution(params, problem)
    ref = dense_trajectory_gaussian(params, problem)
    np.testing.assert_allclose(g.joint_cov()[n:, n:], ref.cov, atol=1e-9)
    assert g.log_normalizer == pytest.approx(ref.log_normalizer, rel=1e-10)


@pytest.mark.parametrize("n", [1, 2])
def test_long_horizon_and_near_singular_theta_stay_exact(n):
    """T = 300 with Theta's eigenvalues from 1e-9 to 1 and dt = 0.05: the Riccati pass equals the
    dense Cholesky of the (300 n)-dimensional precision; covariances stay positive semi-definite."""
    rng = np.random.default_rng(5)
    T = 300
    Q, _ = np.linalg.qr(rng.standard_normal((4 * n + 1, 4 * n + 1)))
    theta = Q @ np.diag(np.logspace(-9, 0, 4 * n + 1)) @ Q.T
    params = WaypointLQRParams(0.5 * (theta + theta.T), np.eye(3 * n), 10 * np.eye(3 * n))
    problem = _problem(rng, n, T, 6, dt=0.05)
    g = trajectory_distribution(params, problem)
    ref = dense_trajectory_gaussian(params, problem)
    assert np.all(np.isfinite(g.state_cov))
    np.testing.assert_allclose(g.mean, ref.mean, rtol=0, atol=1e-6 * np.abs(ref.mean).max())
    diag = np.array([ref.cov[t * n : (t + 1) * n, t * n : (t + 1) * n] for t in range(T)])
    np.testing.assert_allclose(g.marginal_cov[1:], diag, rtol=0, atol=1e-6 * np.abs(diag).max())
    assert g.log_normalizer == pytest.approx(ref.log_normalizer, rel=1e-8)
    assert np.linalg.eigvalsh(g.state_cov[1:]).min() > -1e-9 * np.abs(g.state_cov).max()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(0, 8), T=st.integers(1, 30))
def test_waypoint_times_are_increasing_and_follow_arc_length(seed, k, T):
    rng = np.random.default_rng(seed)
    n = 3
    wp = rng.standard_normal((k, n))
    if k > T - 1:
        with pytest.raises(hioc.InvalidParameterError, match="do not fit"):
            assign_waypoint_times(wp, np.zeros(n), np.ones(n), T)
        return
    times = assign_waypoint_times(wp, np.zeros(n), np.ones(n), T)
    assert times.shape == (k,) and np.all(np.diff(times) >= 1)
    assert k == 0 or (times[0] >= 1 and times[-1] <= T - 1)
    WaypointProblem(np.zeros(n), np.ones(n), wp, times, T)  # accepted as valid


def test_waypoint_times_on_a_straight_line_are_proportional():
    line = np.linspace(0, 1, 6)[:, None] * np.ones(2)
    np.testing.assert_array_equal(
        assign_waypoint_times(line[1:-1], line[0], line[-1], 100), [20, 40, 60, 80]
    )
    p = WaypointProblem.from_path(line, 10)
    np.testing.assert_array_equal(p.times, [2, 4, 6, 8])
    np.testing.assert_array_equal(p.waypoints, line[1:-1])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"times": [3, 3]}, "strictly increasing"),
        ({"times": [0, 3]}, "strictly increasing"),
        ({"times": [1.0, 2.0]}, "int array"),
        ({"goal": [1.0]}, "goal must be"),
        ({"horizon": 0}, "horizon"),
        ({"dt": -1.0}, "dt"),
        ({"waypoints": [[0.0, np.nan], [1.0, 1.0]]}, "finite"),
    ],
)
def test_problem_refuses_bad_input(kwargs, match):
    args = {"start": [0.0, 0.0], "goal": [1.0, 1.0], "waypoints": [[0.3, 0.3], [0.6, 0.6]], "times": [2, 4], "horizon": 6}  # fmt: skip
    args.update(kwargs)
    with pytest.raises(hioc.InvalidParameterError, match=match):
        WaypointProblem(**args)


def test_demonstration_refuses_a_wrong_start_or_length():
    p = WaypointProblem([0.0], [1.0], [[0.5]], [2], 4)
    with pytest.raises(hioc.InvalidDemonstrationError, match="start"):
        WaypointDemonstration(p, np.ones((5, 1)))
    with pytest.raises(hioc.InvalidDemonstrationError, match="shape"):
        WaypointDemonstration(p, np.zeros((4, 1)))


@pytest.mark.parametrize("structure", ["full", "diagonal"])
def test_parameter_vector_round_trips(structure):
    rng = np.random.default_rng(6)
    n = 2
    w = rng.standard_normal(n_parameters(n, structure))
    scales = (rng.uniform(0.5, 2, 9), rng.uniform(0.5, 2, 6), rng.uniform(0.5, 2, 6))
    params = matrices_from_vector(w, n, structure, scales)
    for M in (params.theta, params.theta_w, params.theta_f):
        assert np.linalg.eigvalsh(M).min() > 0
    np.testing.assert_allclose(vector_from_matrices(params, structure, scales), w, atol=1e-10)


def test_fit_recovers_the_generating_model_on_held_out_trajectories():
    """Expectation matching on 80 trajectories of a known full-Theta model (1 joint, 27 weights):
    on 80 new trajectories the fitted model scores within 0.35 nats per trajectory of the true
    model (the expected gap of a maximum-likelihood fit is about 27 / (2 * 80) = 0.17) and 1 nat
    above the moment-matched diagonal cost it starts from; its gradient vanishes there (the
    model's expected statistics equal the demonstrations')."""
    rng = np.random.default_rng(8)
    n, T = 1, 10
    true = _params(rng, n)

    def draw(count):
        out = []
        for _ in range(count // 4):
            problem = _problem(rng, n, T, 2)
            out += [WaypointDemonstration(problem, x) for x in trajectory_distribution(true, problem).sample(4, rng)]  # fmt: skip
        return out

    train, test = draw(80), draw(80)
    model = WaypointLQR(l2=0.0, log_bound=20.0, max_iter=300, tol=1e-7, progress=False).fit(train)
    assert model.converged_

    def score(params):
        return np.mean([trajectory_distribution(params, d.problem).log_prob(d.trajectory) for d in test])  # fmt: skip

    start = matrices_from_vector(np.zeros(model.weights_.size), n, "full", model._scales())
    assert model.score(test) > score(true) - 0.35
    assert model.score(test) > score(start)
    _, grad = waypoint_lqr_objective(model.weights_, train, scales=model._scales())
    assert np.abs(grad).max() < 1e-3 and model.grad_norm_ < 1e-3


def test_fit_reaches_the_optimum_where_expectations_match():
    """Convergence on a small case (1 joint, T = 4, one waypoint, 800 trajectories of a model
    whose maximum-likelihood fit is interior to the positive definite cone, no L2): the fit stops
    on its tolerance with a projected gradient below 1e-6, the model's expected statistics equal
    the demonstrations' to 1e-6 of their scale (the paper's expectation matching), and the mean
    NLL computed by the dense Gaussians of hioc.lqr.dense (independent code) equals the fit's
    loss and rises in every direction around the fitted weights."""
    from hioc.lqr import dense_trajectory_gaussian as dense

    rng = np.random.default_rng(7)
    n, T = 1, 4
    true = WaypointLQRParams(_pd(rng, 5, 3.0), _pd(rng, 3, 3.0), _pd(rng, 3, 3.0))
    problems = [_problem(rng, n, T, 1) for _ in range(4)]
    demos = [WaypointDemonstration(p, x) for p in problems
             for x in trajectory_distribution(true, p).sample(200, rng)]  # fmt: skip
    model = WaypointLQR(l2=0.0, log_bound=20.0, tol=1e-15, max_iter=2000, progress=False)
    model.fit(demos)
    assert model.converged_ and model.grad_norm_ < 1e-6
    assert model.moment_residual_ < 1e-6

    def dense_nll(w):
        params = matrices_from_vector(w, n, "full", model._scales())
        out = 0.0
        for p in problems:
            g = dense(params, p)
            x = np.array([d.trajectory[1:].ravel() for d in demos if d.problem is p])
            out -= multivariate_normal(g.mean[1:].ravel(), g.cov).logpdf(x).sum()
        return out / len(demos)

    at = dense_nll(model.weights_)
    assert abs(at - model.loss_) < 1e-8 * max(1.0, abs(at))
    for _ in range(10):
        v = rng.standard_normal(model.weights_.size)
        v *= 1e-2 / np.linalg.norm(v)
        assert dense_nll(model.weights_ + v) > at and dense_nll(model.weights_ - v) > at
