"""Tabular MDPs and maximum causal entropy inference.

Facts checked: the soft values, policies and occupancies equal imitation's ``mce_partition_fh`` /
``mce_occupancy_measures`` (skipped where imitation is not installed), a dense numpy reference and the
graph engine (deterministic case); occupancies equal brute-force enumeration of trajectories; the
soft value equals expected reward plus causal entropy; the log-likelihood gradient equals finite
differences and has zero mean under the model; bad input raises typed errors naming state and action.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

import hioc
from hioc.errors import (
    ConvergenceError,
    DivergenceError,
    InvalidDemonstrationError,
    InvalidMDPError,
)
from hioc.mdp import (
    MDPTrajectory,
    TabularMDP,
    mce_gradient,
    mce_log_likelihood,
    mce_occupancy,
    mce_values,
)


def random_transitions(rng, S, A, density=0.3):
    """A random stochastic (S, A, S) tensor; ``density`` < 1 leaves most entries zero."""
    P = rng.random((S, A, S)) * (rng.random((S, A, S)) < density)
    P[np.arange(S), :, rng.integers(0, S, S)] += 0.05  # every row non-empty
    return P / P.sum(axis=2, keepdims=True)


def sample_demos(rng, mdp, n, length):
    """Random feasible trajectories (uniform actions)."""
    P = mdp.dense()
    demos = []
    for _ in range(n):
        s = int(rng.choice(mdp.n_states, p=mdp.initial))
        states, actions = [s], []
        for _ in range(length):
            if mdp.terminal[s]:
                break
            a = int(rng.choice(np.flatnonzero(mdp.available[s])))
            s = int(rng.choice(mdp.n_states, p=P[s, a]))
            actions.append(a)
            states.append(s)
        if actions:
            demos.append(MDPTrajectory(mdp, np.array(states), np.array(actions)))
    return demos


def reference_values(P, R, H, gamma, terminal=None):
    """Dense numpy soft Bellman recursion (independent of the kernels): V (H + 1, S), Q (H, S, A)."""
    S, A, _ = P.shape
    term = np.zeros(S, bool) if terminal is None else terminal
    V = np.zeros((H + 1, S))
    Q = np.zeros((H, S, A))
    for t in range(H - 1, -1, -1):
        Q[t] = R + gamma * P @ V[t + 1]
        V[t] = np.where(term, 0.0, logsumexp(Q[t], axis=1))
    return V, Q


# ----------------------------------------------------------------------------- parity: imitation
imitation_cases = [
    (seed, density, H, gamma)
    for seed, density in [(0, 1.0), (1, 0.15), (2, 0.4)]
    for H in (1, 2, 10, 60)
    for gamma in (1.0, 0.9, 0.5)
]


# The tests that import torch (imitation's import of it: ~5 CPU s) run on one xdist worker, with
# tests/test_mce.py's torch example: torch is imported once a session, not once a worker.
@pytest.mark.xdist_group("torch")
@pytest.mark.parametrize(("seed", "density", "H", "gamma"), imitation_cases)
def test_equals_imitation(seed, density, H, gamma):
    """V, Q, pi, D and Dcum equal imitation's to 1e-8 (skipped where imitation is absent)."""
    mce_irl = pytest.importorskip("imitation.algorithms.mce_irl")
    base_envs = pytest.importorskip("seals.base_envs")
    rng = np.random.default_rng(seed)
    S, A = int(rng.integers(5, 40)), int(rng.integers(1, 6))
    P = random_transitions(rng, S, A, density)
    reward = rng.normal(0.0, 2.0, S)
    init = rng.dirichlet(np.ones(S))
    env = base_envs.TabularModelPOMDP(
        transition_matrix=P, observation_matrix=np.eye(S), reward_matrix=reward, horizon=H,
        initial_state_dist=init,
    )  # fmt: skip
    V, Q, pi = mce_irl.mce_partition_fh(env, reward=reward, discount=gamma)
    D, Dcum = mce_irl.mce_occupancy_measures(env, reward=reward, pi=pi, discount=gamma)

    mdp = TabularMDP.from_dense(P, initial=init, horizon=H, discount=gamma)
    if density < 1.0:
        assert mdp.n_transitions < 0.6 * S * A * S
    soft = mce_values(mdp, reward)
    np.testing.assert_allclose(soft.values[:H], V, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(soft.values[H], 0.0)
    np.testing.assert_allclose(soft.Q, Q, rtol=0, atol=1e-8)
    np.testing.assert_allclose(soft.pi, pi, rtol=0, atol=1e-8)
    occ = mce_occupancy(mdp, soft, by_time=True)
    np.testing.assert_allclose(occ.by_time, D, rtol=0, atol=1e-8)
    np.testing.assert_allclose(occ.state, Dcum, rtol=0, atol=1e-8)
    lean = mce_occupancy(mdp, soft)  # without the per-time table: the same totals
    np.testing.assert_allclose(lean.state, Dcum, rtol=0, atol=1e-8)
    np.testing.assert_allclose(lean.state_action, occ.state_action, rtol=0, atol=1e-10)
    # State-action occupancy: sum_t gamma^t D[t] pi[t], from imitation's own arrays.
    expected_sa = np.einsum("t,ts,tsa->sa", gamma ** np.arange(H), D[:H], pi)
    np.testing.assert_allclose(occ.state_action, expected_sa, rtol=0, atol=1e-8)


@pytest.mark.xdist_group("torch")
def test_equals_imitation_from_seals_env():
    """A seals environment read by from_gym gives imitation's numbers for its own reward."""
    mce_irl = pytest.importorskip("imitation.algorithms.mce_irl")
    base_envs = pytest.importorskip("seals.base_envs")
    rng = np.random.default_rng(7)
    P = random_transitions(rng, 15, 4, 0.3)
    reward = rng.normal(size=15)
    env = base_envs.TabularModelPOMDP(
        transition_matrix=P, observation_matrix=np.eye(15), reward_matrix=reward, horizon=12
    )
    mdp, r = TabularMDP.from_gym(env)
    assert mdp.horizon == 12 and mdp.initial[0] == 1.0
    V, Q, pi = mce_irl.mce_partition_fh(env)
    D, Dcum = mce_irl.mce_occupancy_measures(env)
    soft = mce_values(mdp, r)
    np.testing.assert_allclose(soft.values[:12], V, atol=1e-8, rtol=0)
    np.testing.assert_allclose(soft.Q, Q, atol=1e-8, rtol=0)
    np.testing.assert_allclose(soft.pi, pi, atol=1e-8, rtol=0)
    occ = mce_occupancy(mdp, soft, by_time=True)
    np.testing.assert_allclose(occ.by_time, D, atol=1e-8, rtol=0)
    np.testing.assert_allclose(mce_occupancy(mdp, soft).state, Dcum, atol=1e-8, rtol=0)


# ----------------------------------------------------------------------------- references
@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    H=st.integers(1, 12),
    gamma=st.sampled_from([1.0, 0.95, 0.3]),
    per_action=st.booleans(),
)
def test_finite_horizon_matches_dense_reference(seed, H, gamma, per_action):
    rng = np.random.default_rng(seed)
    S, A = int(rng.integers(2, 12)), int(rng.integers(1, 5))
    P = random_transitions(rng, S, A, 0.5)
    term = rng.random(S) < 0.2
    R = rng.normal(size=(S, A)) if per_action else rng.normal(size=S)
    mdp = TabularMDP.from_dense(P, horizon=H, discount=gamma, terminal=term)
    soft = mce_values(mdp, R)
    P_eff = P.copy()
    P_eff[term] = 0.0
    V, Q = reference_values(P_eff, R if per_action else R[:, None], H, gamma, term)
    np.testing.assert_allclose(soft.values, V, atol=1e-10, rtol=0)
    Q[:, term, :] = -np.inf
    np.testing.assert_allclose(soft.Q, Q, atol=1e-10, rtol=0)
    pi = soft.pi
    np.testing.assert_allclose(pi[:, ~term].sum(axis=2), 1.0, atol=1e-12)
    assert np.all(pi[:, term] == 0.0)


def _enumerate(mdp, soft):
    """Every trajectory with its probability under the MCE policy: (prob, states, actions)."""
    P = mdp.dense()
    H = mdp.horizon
    out = []

    def grow(prob, states, actions):
        s, t = states[-1], len(actions)
        if t == H or mdp.terminal[s]:
            out.append((prob, states, actions))
            return
        pi = soft.policy(t)[s]
        for a in np.flatnonzero(pi > 0):
            for s2 in np.flatnonzero(P[s, a]):
                grow(prob * pi[a] * P[s, a, s2], [*states, int(s2)], [*actions, int(a)])

    for s0 in np.flatnonzero(mdp.initial):
        grow(mdp.initial[s0], [int(s0)], [])
    return out


def _small_mdp(seed, H, gamma=1.0, terminals=True):
    rng = np.random.default_rng(seed)
    S, A = 4, 2
    P = random_transitions(rng, S, A, 0.4)
    term = np.zeros(S, bool)
    if terminals:
        term[S - 1] = True
    init = rng.dirichlet(np.ones(S))
    mdp = TabularMDP.from_dense(P, horizon=H, discount=gamma, terminal=term, initial=init)
    return mdp, rng.normal(size=(S, A))


@pytest.mark.parametrize(("seed", "gamma"), [(0, 1.0), (1, 0.7), (2, 1.0)])
def test_occupancy_and_entropy_by_enumeration(seed, gamma):
    """Occupancies are the discounted visit counts over all trajectories; V_0 is expected reward
    plus causal entropy (gamma = 1)."""
    H = 4
    mdp, R = _small_mdp(seed, H, gamma)
    soft = mce_values(mdp, R)
    occ = mce_occupancy(mdp, soft)
    state, sa = np.zeros(mdp.n_states), np.zeros_like(R)
    total, value = 0.0, 0.0
    for prob, states, actions in _enumerate(mdp, soft):
        total += prob
        for t, s in enumerate(states):
            state[s] += prob * gamma**t
        gain = 0.0
        for t, (s, a) in enumerate(zip(states, actions, strict=False)):
            sa[s, a] += prob * gamma**t
            gain += R[s, a] - np.log(soft.policy(t)[s, a])
        value += prob * gain
    assert total == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(occ.state, state, atol=1e-12)
    np.testing.assert_allclose(occ.state_action, sa, atol=1e-12)
    if gamma == 1.0:
        assert value == pytest.approx(mdp.initial @ soft.values[0], abs=1e-10)


def test_expected_gradient_is_zero_under_the_model():
    """E_tau[d log p(tau) / d r] = 0 at the model's own reward (enumeration of all trajectories)."""
    mdp, R = _small_mdp(3, 3)
    soft = mce_values(mdp, R)
    mean = np.zeros_like(R)
    for prob, states, actions in _enumerate(mdp, soft):
        if actions:
            demo = MDPTrajectory(mdp, np.array(states), np.array(actions))
            mean += prob * mce_gradient(mdp, R, [demo])[1]
    np.testing.assert_allclose(mean, 0.0, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    case=st.sampled_from([(5, 1.0), (5, 0.8), (None, 0.8), (None, 1.0)]),
    per_action=st.booleans(),
)
def test_gradient_matches_finite_differences(seed, case, per_action):
    H, gamma = case
    rng = np.random.default_rng(seed)
    S, A = int(rng.integers(3, 9)), int(rng.integers(1, 4))
    P = random_transitions(rng, S, A, 0.5)
    P[:, :, 0] += 0.2  # every step ends with probability >= 1/6: the undiscounted values converge
    P /= P.sum(axis=2, keepdims=True)
    term = np.zeros(S, bool)
    term[0] = True
    mdp = TabularMDP.from_dense(
        P, horizon=H, discount=gamma, terminal=term, initial=np.eye(S)[S - 1]
    )
    shape = (S, A) if per_action else (S,)
    R = rng.normal(0.0, 0.5, shape)
    demos = sample_demos(rng, mdp, 3, H or 6)
    if not demos:
        return
    _, grad = mce_gradient(mdp, R, demos)
    fd = np.zeros(shape)
    eps = 1e-6
    for idx in np.ndindex(shape):
        up, down = R.copy(), R.copy()
        up[idx] += eps
        down[idx] -= eps
        fd[idx] = (
            mce_log_likelihood(mdp, up, demos).sum() - mce_log_likelihood(mdp, down, demos).sum()
        ) / (2 * eps)
    np.testing.assert_allclose(grad, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_log_likelihood_is_sum_of_log_policy():
    mdp, R = _small_mdp(4, 5)
    soft = mce_values(mdp, R)
    demo = sample_demos(np.random.default_rng(0), mdp, 1, 5)[0]
    expected = sum(
        np.log(soft.policy(t)[s, a])
        for t, (s, a) in enumerate(zip(demo.states, demo.actions, strict=False))
    )
    assert mce_log_likelihood(mdp, soft, [demo])[0] == pytest.approx(expected, abs=1e-12)


# ----------------------------------------------------------------------------- infinite horizon
def test_discounted_infinite_horizon_is_the_long_finite_limit():
    rng = np.random.default_rng(5)
    P = random_transitions(rng, 30, 4, 0.2)
    R = rng.normal(size=(30, 4))
    inf = TabularMDP.from_dense(P, discount=0.8)
    fin = inf.replace(horizon=200)  # 0.8^200 ~ 4e-20: the truncation is invisible
    v_inf, v_fin = mce_values(inf, R, tol=1e-12), mce_values(fin, R)
    np.testing.assert_allclose(v_inf.values, v_fin.values[0], atol=1e-10)
    np.testing.assert_allclose(v_inf.policy(), v_fin.policy(0), atol=1e-10)
    occ_inf, occ_fin = mce_occupancy(inf, v_inf), mce_occupancy(fin, v_fin)
    np.testing.assert_allclose(occ_inf.state, occ_fin.state, atol=1e-9)
    np.testing.assert_allclose(occ_inf.state_action, occ_fin.state_action, atol=1e-9)
    # Fixed point: V = softmax(R + gamma P V).
    np.testing.assert_allclose(
        v_inf.values, logsumexp(R + 0.8 * P @ v_inf.values, axis=1), atol=1e-10
    )
    warm = mce_values(inf, R * 1.01, init=v_inf, tol=1e-12)
    cold = mce_values(inf, R * 1.01, tol=1e-12)
    assert warm.sweeps < cold.sweeps
    np.testing.assert_allclose(warm.values, cold.values, atol=1e-10)


def test_undiscounted_divergence_is_detected():
    """A loop with positive soft reward and no pull to the terminal: Z is infinite, raise."""
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = P[1, 0, 0] = 1.0  # loop 0 <-> 1
    P[0, 1, 2] = P[1, 1, 2] = 1.0  # exit to terminal 2
    term = np.array([False, False, True])
    mdp = TabularMDP.from_dense(P, terminal=term)
    with pytest.raises(DivergenceError, match="diverge"):
        mce_values(mdp, np.array([0.5, 0.5, 0.0]))
    # Costly loop (reward -2 a step): converges, and equals the closed form V = log(1 + e^-2) - 2 ...
    soft = mce_values(mdp, np.array([-2.0, -2.0, 0.0]), tol=1e-13)
    # V0 = log(e^{-2 + V1} + e^{-2}), V0 = V1 by symmetry: e^{V} = e^{-2} / (1 - e^{-2}).
    assert soft.values[0] == pytest.approx(np.log(np.exp(-2) / (1 - np.exp(-2))), abs=1e-11)
    with pytest.raises(ConvergenceError):
        mce_values(mdp.replace(discount=0.999999), np.zeros(3), max_sweeps=50)


def test_graph_mdp_equals_graph_engine():
    """Deterministic case: the MDP of a Graph has V = -soft cost-to-go and its flow = edge visits."""
    g = hioc.Graph.from_grid((5, 6), np.full((5, 6, 1), 2.0), connectivity=8)
    w = np.array([1.0])
    costs = g.edge_costs(w)
    goal, start = 7, 20
    soft = hioc.soft_cost_to_go(g, costs, goal, tol=1e-13)
    mdp = TabularMDP.from_graph(g, terminal=goal, initial=np.eye(g.n_nodes)[start])
    values = mce_values(mdp, mdp.rewards(-w), tol=1e-13)
    np.testing.assert_allclose(values.values, -soft.values, atol=1e-10)
    occ = mce_occupancy(mdp, values, tol=1e-14)
    visits = hioc.expected_edge_visits(g, costs, start, goal, values=soft)
    rows = np.repeat(np.arange(mdp.n_states * mdp.n_actions), np.diff(mdp.indptr))
    flow = np.zeros(g.n_edges)
    flow[~mdp.terminal[g.tails]] = occ.state_action.ravel()[rows]
    np.testing.assert_allclose(flow, visits, atol=1e-9)
    assert occ.state[goal] == pytest.approx(1.0, abs=1e-10)  # every episode ends at the goal


# ----------------------------------------------------------------------------- records and errors
def test_from_dense_round_trip_and_features():
    rng = np.random.default_rng(2)
    P = random_transitions(rng, 6, 3, 0.4)
    tf = rng.normal(size=(6, 3, 6, 2))
    mdp = TabularMDP.from_dense(
        P, horizon=3, state_features=rng.normal(size=(6, 1)),
        action_features=rng.normal(size=(6, 3, 2)), transition_features=tf,
    )  # fmt: skip
    np.testing.assert_allclose(mdp.dense(), P)
    assert mdp.n_transitions == np.count_nonzero(P)
    F = mdp.features()
    assert F.shape == (18, 5) and mdp.n_features == 5
    np.testing.assert_allclose(F[:, 0], np.repeat(mdp.state_features[:, 0], 3))
    np.testing.assert_allclose(F[:, 1:3], mdp.action_features.reshape(18, 2))
    np.testing.assert_allclose(F[:, 3:], np.einsum("sat,satd->sad", P, tf).reshape(18, 2))
    w = rng.normal(size=5)
    np.testing.assert_allclose(mdp.rewards(w), (F @ w).reshape(6, 3))


def test_from_gymnasium_toy_text():
    gym = pytest.importorskip("gymnasium")
    env = gym.make("FrozenLake-v1", is_slippery=True)
    mdp, R = TabularMDP.from_gym(env, discount=0.95)
    base = env.unwrapped
    assert mdp.n_states == 16 and mdp.n_actions == 4 and mdp.horizon == 100
    assert set(np.flatnonzero(mdp.terminal)) == {5, 7, 11, 12, 15}  # holes and the goal
    P = mdp.dense()
    for s in np.flatnonzero(~mdp.terminal):
        for a in range(4):
            expected = np.zeros(16)
            for p, s2, _, _ in base.P[s][a]:
                expected[s2] += p
            np.testing.assert_allclose(P[s, a], expected)
    assert R[14, 2] == pytest.approx(1 / 3)  # right from 14: goal with probability 1/3
    np.testing.assert_allclose(mdp.initial, base.initial_state_distrib)


def _csr(P):
    S, A, _ = P.shape
    rows, cols = np.nonzero(P.reshape(S * A, S))
    indptr = np.zeros(S * A + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=S * A), out=indptr[1:])
    return S, A, indptr, cols, P.reshape(S * A, S)[rows, cols]


def test_invalid_input_names_state_and_action():
    P = np.full((3, 2, 3), 1 / 3)
    bad = P.copy()
    bad[1, 1, 2] = 0.5
    with pytest.raises(InvalidMDPError, match=r"state 1, action 1 sum to"):
        TabularMDP.from_dense(bad, horizon=2)
    neg = P.copy()
    neg[2, 0, 0], neg[2, 0, 1] = -0.1, 0.1 + 1 / 3
    with pytest.raises(InvalidMDPError, match=r"P\(0 \| state 2, action 0\) = -0.1"):
        TabularMDP.from_dense(neg, horizon=2)
    S, A, indptr, cols, probs = _csr(P)
    probs = probs.copy()
    probs[4] = -probs[4]
    with pytest.raises(InvalidMDPError, match=r"state 0, action 1\) = -0.33"):
        TabularMDP(S, A, indptr, cols, probs, horizon=2)
    cols = cols.copy()
    cols[7] = 9
    with pytest.raises(InvalidMDPError, match="state 1, action 0 leads to state 9"):
        TabularMDP(S, A, indptr, cols, np.abs(probs), horizon=2)
    mdp = TabularMDP.from_dense(P, horizon=2)
    with pytest.raises(InvalidMDPError, match=r"state 2, action 1 is nan"):
        mce_values(mdp, np.array([[0, 0], [0, 0], [0, np.nan]]))
    with pytest.raises(InvalidMDPError, match=r"state 1 is inf"):
        mce_values(mdp, np.array([0, np.inf, 0]))
    with pytest.raises(InvalidMDPError, match=r"reward must have shape"):
        mce_values(mdp, np.zeros(4))
    for h in (0, -3, 2.5, True):
        with pytest.raises(InvalidMDPError, match="horizon must be an int >= 1"):
            TabularMDP.from_dense(P, horizon=h)
    with pytest.raises(InvalidMDPError, match=r"state_features must have shape \(3, 'd'\)"):
        TabularMDP.from_dense(P, horizon=2, state_features=np.ones((4, 2)))
    with pytest.raises(InvalidMDPError, match=r"action_features must have shape \(3, 2, 'd'\)"):
        TabularMDP.from_dense(P, horizon=2, action_features=np.ones((3, 3, 1)))
    with pytest.raises(InvalidMDPError, match="transition_features must have shape"):
        TabularMDP.from_dense(P, horizon=2, transition_features=np.ones((3, 2, 3)))
    with pytest.raises(InvalidMDPError, match="non-finite value at index"):
        TabularMDP.from_dense(P, horizon=2, state_features=[[1.0], [np.nan], [0.0]])
    with pytest.raises(InvalidMDPError, match="discount must be a float in"):
        TabularMDP.from_dense(P, horizon=2, discount=1.5)
    with pytest.raises(InvalidMDPError, match="needs terminal states"):
        TabularMDP.from_dense(P)
    with pytest.raises(InvalidMDPError, match="initial must sum to 1"):
        TabularMDP.from_dense(P, horizon=2, initial=[0.5, 0.2, 0.2])
    stuck = P.copy()
    stuck[1] = 0.0
    with pytest.raises(InvalidMDPError, match="state 1 has no available action"):
        TabularMDP.from_dense(stuck, horizon=2)
    assert issubclass(InvalidMDPError, hioc.HiocError)


def test_invalid_trajectories():
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = P[1, 0, 2] = P[1, 1, 0] = 1.0
    P[0, 1] = [0.5, 0.5, 0.0]
    mdp = TabularMDP.from_dense(P, horizon=3, terminal=np.array([False, False, True]))
    MDPTrajectory(mdp, [0, 1, 2], [0, 0])  # fine: ends in the terminal state
    with pytest.raises(InvalidDemonstrationError, match="step 1: state 1, action 1 cannot lead"):
        MDPTrajectory(mdp, [0, 1, 2], [0, 1])
    with pytest.raises(InvalidDemonstrationError, match="terminal state 2"):
        MDPTrajectory(mdp, [0, 1, 2], [0, 0, 0])
    with pytest.raises(InvalidDemonstrationError, match="more than the MDP's horizon 3"):
        MDPTrajectory(mdp, [0, 0, 0, 0], [1, 1, 1, 1])
    with pytest.raises(InvalidDemonstrationError, match="outside 0..1"):
        MDPTrajectory(mdp, [0], [2])
    other = mdp.replace(horizon=4)
    with pytest.raises(InvalidDemonstrationError, match="another TabularMDP"):
        mce_gradient(other, np.zeros(3), [MDPTrajectory(mdp, [0], [0])])


def test_enumeration_helper_is_exhaustive():
    """The brute-force helper itself: trajectory probabilities sum to one for any policy table."""
    mdp, R = _small_mdp(9, 3)
    soft = mce_values(mdp, R)
    probs = [p for p, _, _ in _enumerate(mdp, soft)]
    assert sum(probs) == pytest.approx(1.0, abs=1e-12)
    assert len(probs) > len(list(itertools.product(range(2), repeat=2)))


def test_stored_and_recomputed_policy_agree():
    """Forward passes from the stored log-policy equal those that recompute Q from V."""
    rng = np.random.default_rng(11)
    P = random_transitions(rng, 25, 4, 0.3)
    term = np.zeros(25, bool)
    term[3] = True
    mdp = TabularMDP.from_dense(P, horizon=9, discount=0.9, terminal=term)
    R = rng.normal(size=(25, 4))
    kept, lean = mce_values(mdp, R, store_policy=True), mce_values(mdp, R, store_policy=False)
    assert kept.log_policy is not None and lean.log_policy is None
    np.testing.assert_allclose(kept.pi, lean.pi, atol=1e-14)
    a, b = mce_occupancy(mdp, kept, by_time=True), mce_occupancy(mdp, lean, by_time=True)
    np.testing.assert_allclose(a.by_time, b.by_time, atol=1e-14)
    np.testing.assert_allclose(a.state_action, b.state_action, atol=1e-14)
    demos = sample_demos(rng, mdp, 5, 9)
    np.testing.assert_allclose(
        mce_gradient(mdp, R, demos, values=kept)[1],
        mce_gradient(mdp, R, demos, values=lean)[1],
        atol=1e-12,
    )
