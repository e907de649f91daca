"""Parallel MaxEnt objective (issue 18, item 1): a fit on an executor equals the serial fit, the
partial sums are reduced in a fixed order, and each chunk of groups is shipped once per worker."""

from __future__ import annotations

import pickle
import random
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

import hioc
from hioc.estimators.maxent import group_demonstrations, grouped_objective, parallel_objective


def many_groups(seed: int = 0, size: int = 6) -> list[hioc.Demonstration]:
    """Three grids x four goals: 12 (graph, goal) groups."""
    rng = np.random.default_rng(seed)
    demos = []
    for _ in range(3):
        feats = rng.uniform(0.2, 1.0, (size, size, 3))
        feats[..., 0] = 1.0
        g = hioc.Graph.from_grid((size, size), feats, connectivity=4)
        costs = g.edge_costs(np.array([2.0, 1.0, 1.5]))
        for goal in [size * size - 1, size - 1, size * (size - 1), size * size // 2]:
            demos += [
                hioc.Demonstration(g, p) for p in hioc.sample_paths(g, costs, 0, goal, 2, rng)
            ]
    return demos


class ShuffledExecutor(Executor):
    """Runs the tasks of a batch in a random order when the first result is asked for."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.pending: list[tuple[Future, object, tuple]] = []

    def submit(self, fn, /, *args, **kwargs):
        fut = Future()
        self.pending.append((fut, fn, args))
        fut.result = self._runner(fut.result)
        return fut

    def _runner(self, original):
        def result(timeout=None):
            batch, self.pending = self.pending, []
            self.rng.shuffle(batch)
            for f, fn, args in batch:
                f.set_result(fn(*args))
            return original(timeout)

        return result


class RandomRouting(Executor):
    """Sends each task to one of separate one-process pools (each with its own cache), at random
    (seeded): a chunk meets processes that have not seen it."""

    def __init__(self, pools, seed=0):
        self.pools, self.rng = pools, random.Random(seed)

    def submit(self, fn, /, *args, **kwargs):
        return self.rng.choice(self.pools).submit(fn, *args, **kwargs)


@pytest.mark.parametrize("optimizer", ["lbfgs", "eg"])
@pytest.mark.parametrize("horizon", [None, 40])
def test_a_fit_on_two_processes_equals_the_serial_fit(optimizer, horizon):
    demos = many_groups()
    kw = dict(optimizer=optimizer, l2=0.05, max_iter=25, horizon=horizon, progress=False)
    ref = hioc.MaxEntIOC(**kw).fit(demos)
    with ProcessPoolExecutor(2) as ex:
        got = hioc.MaxEntIOC(executor=ex, **kw).fit(demos)
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert abs(got.loss_ - ref.loss_) <= 1e-10
    assert got.n_iter_ == ref.n_iter_


def test_the_reduction_does_not_depend_on_the_finishing_order():
    groups = group_demonstrations(many_groups())
    w = np.array([1.5, 0.7, 1.2])
    values = [
        parallel_objective(ShuffledExecutor(seed), groups, 24, 0.1, None, 1e-10, n_chunks=12)(w)
        for seed in range(4)
    ]
    for loss, grad in values[1:]:
        assert loss == values[0][0]
        np.testing.assert_array_equal(grad, values[0][1])
    serial = grouped_objective(w, groups, 24, 0.1, None, 1e-10)  # cold start, same sum order
    assert values[0][0] == serial[0]
    np.testing.assert_array_equal(values[0][1], serial[1])


def test_chunks_are_shipped_once_per_worker_and_resent_to_workers_that_lack_them():
    groups = group_demonstrations(many_groups())
    w = np.array([1.5, 0.7, 1.2])
    serial = grouped_objective(w, groups, 24, 0.0, None, 1e-10)
    with ThreadPoolExecutor(2) as ex:  # one process: one cache
        fun = parallel_objective(ex, groups, 24, 0.0, None, 1e-10, n_chunks=6)
        for _ in range(5):
            loss, grad = fun(w)
        assert fun.task.n_shipped == len(fun.task.chunks) == 6
    assert abs(loss - serial[0]) <= 1e-12 and np.allclose(grad, serial[1], atol=1e-12)
    pools = [ProcessPoolExecutor(1), ProcessPoolExecutor(1)]
    try:
        fun = parallel_objective(RandomRouting(pools), groups, 24, 0.0, None, 1e-10, n_chunks=5)
        for _ in range(12):
            loss, grad = fun(w)
            assert abs(loss - serial[0]) <= 1e-12
            np.testing.assert_allclose(grad, serial[1], rtol=0, atol=1e-12)
        # misses were answered by shipping the chunk again, but far from every call ships
        assert 5 < fun.task.n_shipped < 5 * 12 / 2
    finally:
        for p in pools:
            p.shutdown()


def test_the_executor_is_not_saved_and_is_passed_back_at_load(tmp_path):
    demos = many_groups()
    with ThreadPoolExecutor(2) as ex:
        model = hioc.MaxEntIOC(executor=ex, max_iter=5, progress=False).fit(demos)
    model.save(tmp_path / "m")
    with pytest.raises(hioc.InvalidParameterError, match="executor=..."):
        hioc.MaxEntIOC.load(tmp_path / "m")
    back = hioc.MaxEntIOC.load(tmp_path / "m", executor=None)
    np.testing.assert_array_equal(back.weights_, model.weights_)


# --------------------------------------------------- Gibbs / IOHC, MCE IOC, multi-scene (issue 18)
def _mdp_demos(seed: int = 3, horizon: int | None = 6) -> list[hioc.MDPTrajectory]:
    """Three slippery grids (three MDPs, shared features), 15 demonstrations each."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(3):
        kw = dict(horizon=horizon) if horizon else dict(discount=0.9)
        mdp = hioc.mdp.slippery_grid(4, 4, patch=1, start="uniform", rng=rng, **kw)
        values = hioc.mdp.mce_values(mdp, mdp.rewards(np.array([0.0, -1.0, -2.0, 0.5, 0.0])))
        out += hioc.mdp.sample_trajectories(mdp, values, 15, rng)
    return out


@pytest.mark.parametrize("loss", ["gibbs_nll", "perceptron", "expert_augmentation", "soft_backup"])
@pytest.mark.parametrize("n_chunks", [1, 5, 40])
def test_decision_chunks_add_up_to_the_whole_objective(loss, n_chunks):
    """Gibbs NLL and every Sec. 4 surrogate are sums over trajectories: the chunks' terms (whole
    trajectories, groups split where there are more chunks than (graph, goal) pairs) add up to the
    loss and gradient of the whole set, value features included."""
    from hioc.estimators.parallel_terms import decision_chunks, decision_loss
    from hioc.estimators.surrogates import SURROGATES, gibbs_nll
    from test_estimator_contract import _road_features

    data = hioc.DecisionSet(many_groups(), _road_features())
    w = np.concatenate([[0.3, -0.2], [1.5, 0.7, 1.2]])
    fn = gibbs_nll if loss == "gibbs_nll" else SURROGATES[loss]
    ref = fn(data, w)
    chunks = decision_chunks(data, n_chunks)
    assert 1 <= len(chunks) <= n_chunks
    assert sum(a.n_decisions for a, _ in chunks) == data.n_decisions
    with ThreadPoolExecutor(2) as ex:
        got = decision_loss(ex, data, loss, n_chunks=n_chunks)(w)
    assert abs(got[0] - ref[0]) <= 1e-10 * max(1.0, abs(ref[0]))
    np.testing.assert_allclose(got[1], ref[1], rtol=1e-12, atol=1e-10)
    values = [
        decision_loss(ShuffledExecutor(s), data, loss, n_chunks=n_chunks)(w) for s in range(3)
    ]
    assert all(v[0] == values[0][0] and np.array_equal(v[1], values[0][1]) for v in values)


@pytest.mark.parametrize(
    "kw",
    [
        dict(max_iter=15),
        dict(optimizer="lbfgs", l2=0.1, surrogate_init="soft_backup", max_iter=8),
        dict(value_features="road", q_feature=True, max_iter=6),
    ],
    ids=["gibbs-eg", "gibbs-lbfgs-surrogate", "iohc-three-stages"],
)
def test_a_gibbs_fit_on_two_processes_equals_the_serial_fit(kw):
    from test_estimator_contract import _road_features

    if kw.get("value_features") == "road":
        kw = dict(kw, value_features=_road_features())
    demos = many_groups()
    ref = hioc.GibbsIOC(progress=False, **kw).fit(demos)
    with ProcessPoolExecutor(2) as ex:
        got = hioc.GibbsIOC(progress=False, executor=ex, **kw).fit(demos)
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert abs(got.loss_ - ref.loss_) <= 1e-10
    assert [r["stage"] for r in got.history_] == [r["stage"] for r in ref.history_]


@pytest.mark.parametrize("horizon", [6, None])
def test_an_mce_fit_over_three_mdps_on_two_processes_equals_the_serial_fit(horizon):
    demos = _mdp_demos(horizon=horizon)
    kw = dict(l2=0.05, max_iter=20, progress=False)
    ref = hioc.MCEIOC(**kw).fit(demos)
    with ProcessPoolExecutor(2) as ex:
        got = hioc.MCEIOC(executor=ex, **kw).fit(demos)
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert got.n_iter_ == ref.n_iter_


def test_a_multi_scene_fit_on_two_processes_equals_the_serial_fit():
    from hioc.estimators.manipulation import MultiSceneMaxEntIOC
    from hioc.estimators.parallel_terms import scene_terms
    from test_estimator_contract import _scene_graphs

    scenes = _scene_graphs()
    kw = dict(l2=0.01, max_iter=10, progress=False)
    ref = MultiSceneMaxEntIOC(**kw).fit(scenes)
    with ProcessPoolExecutor(2) as ex:
        got = MultiSceneMaxEntIOC(executor=ex, **kw).fit(scenes)
        fun = scene_terms(ex, scenes, None)
        fun(ref.weights_)
        # what travels is the scene handles (folder path, sizes, paths), not the graphs
        assert all(len(pickle.dumps(c)) < 20_000 for c in fun.task.chunks)
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert got.n_iter_ == ref.n_iter_


def _threads():
    import numba

    return numba.get_num_threads()


def test_the_process_pool_caps_every_worker_at_one_numba_thread():
    from hioc.parallel import process_pool

    with process_pool(2) as pool:
        assert {f.result() for f in [pool.submit(_threads) for _ in range(4)]} == {1}


def test_terms_cross_packed_into_one_array_and_come_back_bit_for_bit():
    from hioc.parallel import _pack, _unpack

    rng = np.random.default_rng(3)
    terms = [
        (float(x), g)
        for x, g in zip(rng.normal(size=5) * 1e300, rng.normal(size=(5, 4)), strict=True)
    ]
    terms[2] = (np.inf, np.array([np.nan, -0.0, 5e-324, 1.0]))
    packed = _pack(terms)
    assert isinstance(packed[1], np.ndarray) and packed[1].shape == (5, 5)
    back = _unpack(pickle.loads(pickle.dumps(packed)))
    assert [a for a, _ in back] == [a for a, _ in terms]
    for (_, g), (_, h) in zip(back, terms, strict=True):
        assert g.tobytes() == h.tobytes()
    for other in (None, [], [(1.0, np.zeros(2)), (1.0, np.zeros(3))], [(1, np.zeros(2))], "x"):
        assert _unpack(_pack(other)) is other


def test_map_in_order_gives_the_serial_results_in_call_order():
    import time
    from concurrent.futures import ThreadPoolExecutor

    from hioc.parallel import map_in_order

    def slow_square(x, delay):
        time.sleep(delay)  # the first calls finish last
        return x * x

    calls = [(i, 0.02 * (5 - i)) for i in range(6)]
    ticks = []
    with ThreadPoolExecutor(3) as pool:
        got = map_in_order(slow_square, calls, pool, done=lambda: ticks.append(1))
    assert got == map_in_order(slow_square, calls) == [i * i for i in range(6)]
    assert len(ticks) == 6
    with ThreadPoolExecutor(2) as pool, pytest.raises(ZeroDivisionError):
        map_in_order(lambda x: 1 / x, [(1,), (0,)], pool)
