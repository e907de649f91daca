"""Parallel MaxEnt objective (issue 18, item 1): a fit on an executor equals the serial fit, the
partial sums are reduced in a fixed order, and each chunk of groups is shipped once per worker."""

from __future__ import annotations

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


def test_a_fit_on_a_dask_local_cluster_equals_the_serial_fit():
    distributed = pytest.importorskip("distributed")
    demos = many_groups()
    kw = dict(l2=0.05, max_iter=25, progress=False)
    ref = hioc.MaxEntIOC(**kw).fit(demos)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        got = hioc.MaxEntIOC(executor=client.get_executor(), **kw).fit(demos)
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert got.n_iter_ == ref.n_iter_
