"""A simulated 100-scene manipulation fit (small graphs) on a Dask LocalCluster, one worker killed and restarted during it, against the serial fit.

``n_task_scenes`` arm scenes of the laptop task (:func:`hioc.worlds.arm.learning_scenes.
make_learning_scene`) each get ``n_scenes / n_task_scenes`` independent roadmaps of ``n_nodes``
configurations (:func:`hioc.worlds.arm.learning.scene_graph`, k nearest neighbours), the straight
line projected as each one's demonstration: ``n_scenes`` scenes on disk. Rows:

* ``scenes``: their number, sizes and build time;
* ``serial``: :class:`~hioc.estimators.manipulation.MultiSceneMaxEntIOC` in this process;
* ``cluster``: the same fit on a ``LocalCluster(n_workers=workers)``, the scene handles shipped
  once per worker, each worker loading its scenes from disk; right after the first task of
  evaluation ``kill_at`` is submitted, one worker process is SIGKILLed. Dask reschedules its
  tasks, the nanny starts a new worker process, and chunks that the new process lacks are sent
  again. Reported: whether the fit ran to completion, the killed and the new worker's pids, the
  chunks re-sent, and the largest weight difference against the serial fit (it must be <= 1e-10).

    hioc bench parallel-scenes               # 100 scenes of 300 nodes
    hioc bench parallel-scenes --quick       # 4 scenes
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import time
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hioc._validation import check_param
from hioc.bench.common import BenchResult, load_average, peak_rss_mb
from hioc.parallel import ClusterExecutor, default_chunks, local_cluster

__all__ = ["Config", "run"]


@dataclass(frozen=True)
class Config:
    """Size of the 100-scene run.

    Attributes
    ----------
    n_scenes : int
        Scene graphs (training scenes of the fit).
    n_task_scenes : int
        Distinct arm scenes they are drawn on (building one takes a few seconds).
    n_nodes : int
        Roadmap nodes per scene.
    k : int
        Nearest neighbours of the roadmaps.
    max_iter : int
        L-BFGS iterations of the fits.
    workers : int
        Worker processes of the LocalCluster.
    kill_at : int
        The evaluation during which one worker is killed (1 is the first).
    seed : int
    """

    n_scenes: int = 100
    n_task_scenes: int = 5
    n_nodes: int = 300
    k: int = 6
    max_iter: int = 15
    workers: int = 2
    kill_at: int = 4
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """Four scenes of 120 nodes on one arm scene, one worker (killed, its nanny starts a
        new one, which gets every chunk again)."""
        return cls(n_scenes=4, n_task_scenes=1, n_nodes=120, max_iter=4, kill_at=2, workers=1)

    def __post_init__(self) -> None:
        owner = "parallel_scenes.Config"
        for name in ("n_scenes", "n_task_scenes", "n_nodes", "k", "max_iter", "workers", "kill_at"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")


class _KillDuring(Executor):
    """Submits to ``inner``; right after submission number ``at``, SIGKILLs one worker."""

    def __init__(self, inner: ClusterExecutor, client, at: int) -> None:
        self.inner, self.client, self.at, self.n = inner, client, at, 0
        self.killed: tuple[str, int] | None = None

    def record_tasks(self, tasks) -> None:
        self.inner.record_tasks(tasks)

    def submit(self, fn, /, *args, **kwargs):
        future = self.inner.submit(fn, *args, **kwargs)
        self.n += 1
        if self.n == self.at:
            address, pid = sorted(self.client.run(os.getpid).items())[-1]
            os.kill(pid, signal.SIGKILL)
            self.killed = (address, pid)
        return future


def _scenes(config: Config, folder: Path) -> list:
    from hioc.worlds.arm.demonstrators import ArmDemonstration
    from hioc.worlds.arm.learning import scene_graph
    from hioc.worlds.arm.learning_scenes import make_learning_scene

    rng = np.random.default_rng(config.seed)
    tasks = [
        make_learning_scene("laptop", seed=config.seed + i) for i in range(config.n_task_scenes)
    ]
    out = []
    for i in range(config.n_scenes):
        ts = tasks[i % len(tasks)]
        demo = ArmDemonstration(ts, ts.straight_line(20))
        out.append(scene_graph(ts, [demo], folder / f"s{i:03d}", n_nodes=config.n_nodes,
                               k=config.k, rng=rng, name=f"laptop-{i}"))  # fmt: skip
    return out


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Run it (needs dask.distributed)."""
    from hioc.estimators.manipulation import MultiSceneMaxEntIOC

    result = BenchResult(
        "parallel-scenes",
        f"A {config.n_scenes}-scene MaxEnt fit on a {config.workers}-worker LocalCluster with a "
        "worker killed during it, against the serial fit",
        config,
        progress=progress,
    )
    folder = Path(tempfile.mkdtemp(prefix="hioc-bench-scenes-"))
    try:
        t0 = time.perf_counter()
        scenes = _scenes(config, folder)
        result.add(
            "scenes", n_scenes=len(scenes), nodes=int(np.mean([s.n_nodes for s in scenes])),
            edges=int(np.mean([s.n_edges for s in scenes])), features=scenes[0].n_features,
            seconds=time.perf_counter() - t0, load=load_average(),
        )  # fmt: skip
        kw = dict(l2=0.01, max_iter=config.max_iter, progress=False)
        t0 = time.perf_counter()
        ref = MultiSceneMaxEntIOC(**kw).fit(scenes)
        result.add(
            "serial", seconds=time.perf_counter() - t0, n_iter=ref.n_iter_,
            converged=ref.converged_, loss=ref.loss_,
        )  # fmt: skip
        cluster, client = local_cluster(config.workers)
        with cluster, client:
            inner = ClusterExecutor(client.get_executor())
            n_chunks = default_chunks(inner, len(scenes))  # what scene_terms splits into
            ex = _KillDuring(inner, client, at=(config.kill_at - 1) * n_chunks + 1)
            t0 = time.perf_counter()
            model = MultiSceneMaxEntIOC(executor=ex, **kw).fit(scenes)
            seconds = time.perf_counter() - t0
            client.wait_for_workers(config.workers, timeout=120)
            pids = client.run(os.getpid)
            killed_address, killed_pid = ex.killed if ex.killed else ("", -1)
            result.add(
                "cluster", seconds=seconds, completed=True, n_iter=model.n_iter_,
                converged=model.converged_, tasks_submitted=ex.n,
                killed_worker=killed_address, killed_pid=killed_pid,
                workers_after=len(pids), killed_pid_gone=killed_pid not in pids.values(),
                max_abs_weight_difference=float(np.abs(model.weights_ - ref.weights_).max()),
                loss_difference=float(abs(model.loss_ - ref.loss_)),
                tasks_per_worker={w: v["tasks"] for w, v in inner.totals().items()},
            )  # fmt: skip
        result.add("machine", cores=os.cpu_count(), load=load_average(), peak_rss_mb=peak_rss_mb())
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return result
