"""Fits on a real Dask LocalCluster (issue 18, item 4): two worker processes; the distributed fit
equals the local one to 1e-10 for every estimator with an executor, a worker killed in the middle of
a fit (Dask reschedules its tasks, the nanny restarts it) changes nothing, and a fit interrupted
between iterations and resumed on the cluster reaches the uninterrupted weights, redoing no
iteration. Skipped where dask.distributed is not installed (CI installs it: .ci/run)."""

from __future__ import annotations

import os
import signal
from concurrent.futures import Executor

import numpy as np
import pytest

import hioc
from hioc._io import load_model
from hioc.checkpoint import CHECKPOINT_KIND
from hioc.parallel import CHUNKS_PER_WORKER, ClusterExecutor, local_cluster
from test_checkpoint import _Interrupt, _interrupt_at
from test_estimator_contract import _road_features, _scene_graphs
from test_parallel import _mdp_demos, many_groups

distributed = pytest.importorskip("distributed")

# One worker runs this module (`--dist loadgroup`): the module's LocalCluster (two worker processes,
# each importing hioc) then starts once a session, not once on every xdist worker.
pytestmark = pytest.mark.xdist_group("distributed")


@pytest.fixture(scope="module")
def client():
    cluster, c = local_cluster(2)  # what open_executor(workers=2) runs on
    with cluster, c:
        yield c


def _worker_settings():
    import dask
    import numba

    return (
        os.environ.get("NUMBA_NUM_THREADS"), os.environ.get("OPENBLAS_NUM_THREADS"),
        numba.get_num_threads(), dask.config.get("distributed.worker.profile.enabled"),
    )  # fmt: skip


def test_the_local_cluster_runs_one_compute_thread_per_worker_and_no_profiler(client):
    assert set(client.nthreads().values()) == {1}
    assert set(client.run(_worker_settings).values()) == {("1", "1", 1, False)}


def _multi_scene(**kw):
    from hioc.estimators.manipulation import MultiSceneMaxEntIOC

    return MultiSceneMaxEntIOC(**kw)


CASES = [
    pytest.param(hioc.MaxEntIOC, dict(l2=0.05, max_iter=12), many_groups, id="maxent"),
    pytest.param(
        hioc.GibbsIOC,
        dict(value_features=_road_features(), q_feature=True, max_iter=6),
        many_groups,
        id="iohc",
    ),
    pytest.param(hioc.MCEIOC, dict(l2=0.05, max_iter=20), _mdp_demos, id="mce"),
    pytest.param(_multi_scene, dict(l2=0.01, max_iter=10), _scene_graphs, id="multi-scene"),
]


@pytest.mark.parametrize(("cls", "kw", "data"), CASES)
def test_a_fit_on_a_local_cluster_equals_the_local_fit(client, cls, kw, data):
    demos = data()
    ref = cls(progress=False, **kw).fit(demos)
    got = cls(progress=False, executor=client.get_executor(), **kw).fit(demos)
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert abs(got.loss_ - ref.loss_) <= 1e-10
    assert got.n_iter_ == ref.n_iter_


class _KillAWorker(Executor):
    """Submits to ``inner``; right after the ``at``-th submission, SIGKILLs one worker process (the
    tasks it was running or was given are lost with it, and Dask reschedules them)."""

    def __init__(self, inner, client, at):
        self.inner, self.client, self.at, self.n, self.killed = inner, client, at, 0, None

    def submit(self, fn, /, *args, **kwargs):
        future = self.inner.submit(fn, *args, **kwargs)
        self.n += 1
        if self.n == self.at:
            _address, pid = sorted(self.client.run(os.getpid).items())[0]
            os.kill(pid, signal.SIGKILL)
            self.killed = pid
        return future


def test_killing_a_worker_in_the_middle_of_a_fit_gives_the_same_result(client):
    demos = many_groups()
    kw = dict(l2=0.05, max_iter=12, progress=False)
    ref = hioc.MaxEntIOC(**kw).fit(demos)
    client.wait_for_workers(2, timeout=60)
    # 4 chunks per evaluation: the kill lands inside the fourth evaluation's batch of tasks
    ex = _KillAWorker(client.get_executor(), client, at=3 * 4 + 2)
    got = hioc.MaxEntIOC(executor=ex, **kw).fit(demos)
    assert ex.killed is not None and ex.n > 4 * 4
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert got.n_iter_ == ref.n_iter_
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it, as a new process
    assert ex.killed not in client.run(os.getpid).values()


class _Counting(Executor):
    """Counts the objective's evaluations: submissions of chunk 0 (its first one ships the chunk,
    later ones do not, except re-sends to a worker that lacks it, which are not counted)."""

    def __init__(self, inner):
        self.inner, self.evaluations = inner, 0

    def submit(self, fn, /, *args, **kwargs):
        _token, index, chunk = args[:3]
        if index == 0 and (chunk is None or self.evaluations == 0):
            self.evaluations += 1
        return self.inner.submit(fn, *args, **kwargs)


def test_a_fit_interrupted_on_the_cluster_resumes_to_the_same_weights(client, tmp_path):
    demos = many_groups()
    ck = tmp_path / "ck.npz"
    kw = dict(optimizer="eg", l2=0.1, max_iter=10, tol=1e-10, horizon=40, progress=False)
    whole = _Counting(client.get_executor())
    ref = hioc.MaxEntIOC(executor=whole, **kw).fit(demos)
    first = _Counting(client.get_executor())
    with pytest.raises(_Interrupt):  # stopped right after the record of iteration 5
        hioc.MaxEntIOC(executor=first, **kw).fit(demos, checkpoint=ck, callback=_interrupt_at(6))
    saved = load_model(ck, CHECKPOINT_KIND)[0]["extra"]["stages"]["fit"]["history"]
    assert saved[-1]["iteration"] == 5  # the checkpoint holds every finished iteration
    second = _Counting(client.get_executor())
    got = hioc.MaxEntIOC(executor=second, **kw).fit(demos, checkpoint=ck, resume=True)
    np.testing.assert_allclose(got.weights_, ref.weights_, rtol=0, atol=1e-10)
    assert [r["iteration"] for r in got.history_] == [r["iteration"] for r in ref.history_]
    # work redone: the resumed fit's two checks of its start point; no iteration is run twice
    assert first.evaluations + second.evaluations - whole.evaluations <= 2


def test_every_iteration_is_logged_with_the_workers_share(client, capsys):
    ex = ClusterExecutor(client.get_executor())
    hioc.GibbsIOC(executor=ex, max_iter=4, progress=False).fit(
        many_groups(), callback=ex.progress_callback(label="test")
    )
    log = ex.iterations
    assert [e["iteration"] for e in log] == list(range(len(log)))
    workers = set(client.run(os.getpid))
    for e in log:
        assert set(e["workers"]) <= workers
        assert abs(sum(v["share"] for v in e["workers"].values()) - 1.0) < 1e-9
        # one task per chunk and evaluation: CHUNKS_PER_WORKER chunks per worker
        assert sum(v["tasks"] for v in e["workers"].values()) % (CHUNKS_PER_WORKER * 2) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == len(log) and lines[1].startswith("test stage1 1: loss ")


def test_open_executor_refuses_both_a_scheduler_and_workers():
    from hioc.parallel import open_executor

    assert open_executor() is None
    with pytest.raises(hioc.InvalidParameterError, match="not both"):
        open_executor(scheduler="tcp://127.0.0.1:1", workers=2)
    with pytest.raises(hioc.InvalidParameterError, match="int >= 0"):
        open_executor(workers=-1)


def test_the_distributed_guide_runs(client, tmp_path, monkeypatch, capsys):
    """docs/distributed.md: its LocalCluster example runs as written (as a script, __main__).

    Its ``open_executor(workers=2)`` is answered with ``open_executor(scheduler=ADDRESS)`` of the
    module's LocalCluster (what ``open_executor(workers=2)`` starts: :func:`local_cluster`), so
    the block runs through the ``--scheduler`` path on two worker processes without starting a
    second cluster (two nannies and two workers, each importing hioc: ~8 CPU s)."""
    import re
    from pathlib import Path

    import hioc.parallel

    text = (Path(__file__).resolve().parents[1] / "docs" / "distributed.md").read_text()
    block = re.findall(r"```python\n(.*?)```", text, flags=re.S)[0]
    assert "open_executor(workers=2)" in block
    opened = []

    def on_the_module_cluster(*, scheduler=None, workers=0, threads_per_worker=1):
        assert (scheduler, workers, threads_per_worker) == (None, 2, 1)
        ex = open_executor(scheduler=client.scheduler.address)
        opened.append(ex)
        return ex

    open_executor = hioc.parallel.open_executor
    monkeypatch.setattr(hioc.parallel, "open_executor", on_the_module_cluster)
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "docs/distributed.md", "exec"), {"__name__": "__main__"})
    assert "share" in capsys.readouterr().out
    assert len(opened) == 1 and "Dask scheduler tcp://" in opened[0].description
    assert client.status == "running"  # closing the guide's executor left the module's cluster


def test_the_manipulation_run_on_the_cluster_is_the_serial_run(client, tmp_path):
    """Scene graphs, fits and test scenes on two worker processes (``--scheduler``) give the
    results of one process: the same graphs, weights, held-out likelihoods, Table 1 rows and
    locally-optimal IOC runs."""
    from dataclasses import replace

    from hioc.experiments import manipulation_learning as ml

    base = replace(ml.Config.quick(), l2_grid="", n_nodes=300, k=6, n_samples=2, lto_iter=4,
                   chomp_iter=4, local_ioc_iter=1)  # fmt: skip
    serial = ml.run(replace(base, folder=str(tmp_path / "a")), progress=False).tasks[0]
    address = client.scheduler.address
    pooled = ml.run(replace(base, folder=str(tmp_path / "b"), scheduler=address), progress=False)
    pooled = pooled.tasks[0]
    assert pooled["workers"]  # the fits ran on the cluster
    np.testing.assert_allclose(pooled["weights"], serial["weights"], rtol=0, atol=1e-10)
    for key in ("metrics", "accepted_samples", "cost_per_point", "mean_edges"):
        np.testing.assert_equal(pooled[key], serial[key], err_msg=key)  # NaN s.e. of one scene
    np.testing.assert_equal(pooled["table1"]["per_scene"], serial["table1"]["per_scene"])
    np.testing.assert_allclose(
        pooled["heldout"]["per_scene"], serial["heldout"]["per_scene"], atol=1e-9
    )
    for a, b in zip(serial["local_ioc"]["versions"], pooled["local_ioc"]["versions"], strict=True):
        np.testing.assert_allclose(b["weights"], a["weights"], rtol=0, atol=1e-10)
        np.testing.assert_equal(b["test_per_scene"], a["test_per_scene"])
