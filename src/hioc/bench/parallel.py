"""Throughput of a many-group MaxEnt objective on 2 local workers (a process pool, a Dask LocalCluster) against one process, the ceiling of two processes at once, and the per-evaluation overhead.

The objective is :func:`hioc.estimators.maxent.grouped_objective` over ``n_graphs`` random grid
graphs of ``side x side`` cells, 4-connected, 3 features, each with ``goals`` goals (one (graph,
goal) group each, ``n_graphs * goals`` groups, two sampled demonstrations each), infinite horizon,
soft values solved from scratch at every evaluation (as the workers do). Every process that
evaluates it runs numba and BLAS on one thread (:func:`hioc.parallel.limit_threads`,
:func:`hioc.parallel.thread_environment`): the same kernels and the same thread settings
everywhere, one core per process. The serial baseline, the pool and the cluster are timed in turn,
one evaluation each per round (all three see the same machine), once every worker holds every
chunk. Rows (times are medians of ``evaluations`` rounds):

* ``serial``: one evaluation in a process of its own (forked from this one before any pool or
  cluster starts, so no scheduler or client thread shares its GIL): wall and CPU time.
* ``ceiling``: the same evaluation in ``workers`` independent processes at once, against one such
  process alone (forked from this one, nothing shared): ``slowdown`` is how much longer an
  evaluation takes when all of them run together (shared caches, memory bandwidth, the host's
  scheduling of the virtual cores), and ``ceiling_speedup = workers * alone / together`` the
  throughput that no split of the objective over ``workers`` processes can beat on this machine.
* ``pool`` and ``dask``: one evaluation through
  :func:`hioc.estimators.maxent.parallel_objective` on a :func:`hioc.parallel.process_pool` and
  on a :func:`hioc.parallel.local_cluster` of ``workers`` processes, ``chunks_per_worker`` chunks
  each, once every worker holds every chunk: ``speedup`` = serial / parallel wall time (the issue's
  target is 1.6 with 2 workers), ``of_ceiling`` = speedup / ceiling_speedup, the workers' task CPU
  time (``work_ratio``: summed over the workers, against the serial CPU time), the CPU time per
  evaluation of this process (the caller; for Dask also the scheduler and the nannies, which
  live in it) and of the worker processes outside their tasks, and ``outside_tasks_ms``: the
  evaluation's wall time less the busiest worker's time inside its tasks.
* ``overhead``: the same on ``small_side x small_side`` grids (a few ms of work): the
  per-evaluation overhead ``round_trip_ms`` (wall time less the busiest worker's time in its
  tasks; target < 50 ms) for both executors, and a round of no-op tasks.
* ``summary`` and ``machine``: the ratios against their targets; the 1-minute load average before
  and after (the machine is shared: time this on a quiet one) and the cores.

Both executors' loss and gradient are checked against the serial evaluation (1e-10).

    hioc bench parallel                      # 8 graphs of 60 x 60 x 8 goals: 64 groups
    hioc bench parallel --quick              # a few seconds
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

import hioc
from hioc._validation import check_param
from hioc.bench.common import BenchResult, load_average, peak_rss_mb
from hioc.errors import InvalidParameterError
from hioc.estimators.maxent import grouped_objective, parallel_objective
from hioc.parallel import ClusterExecutor, limit_threads, local_cluster, process_pool

__all__ = ["Config", "many_groups", "run"]


@dataclass(frozen=True)
class Config:
    """Size of the parallel benchmark.

    Attributes
    ----------
    n_graphs : int
        Grid graphs.
    side : int
        Cells per side of every grid.
    goals : int
        Goals per graph (groups = n_graphs * goals).
    small_side : int
        Side of the grids of the overhead row.
    workers : int
        Worker processes (of the pool, of the LocalCluster, of the ceiling).
    chunks_per_worker : int
        Chunks the groups are split into per worker.
    evaluations : int
        Timed evaluations of every row (the median is reported).
    seed : int
    """

    n_graphs: int = 8
    side: int = 60
    goals: int = 8
    small_side: int = 4
    workers: int = 2
    chunks_per_worker: int = 1
    evaluations: int = 7
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """A few seconds: one worker of each kind (every code path of two, half the process
        start-ups: a Dask worker process and its nanny import hioc, ~1.5 CPU s each)."""
        return cls(n_graphs=2, side=12, goals=4, evaluations=2, workers=1)

    def __post_init__(self) -> None:
        owner = "parallel.Config"
        for name in (
            "n_graphs", "side", "goals", "small_side", "workers", "chunks_per_worker",
            "evaluations",
        ):  # fmt: skip
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")
        if self.side < 2 or self.small_side < 2:
            raise InvalidParameterError(f"{owner}: side and small_side must be at least 2.")


def many_groups(n_graphs: int, side: int, goals: int, seed: int) -> list:
    """``(graph, goal, start mass, demo feature sum)`` groups: two sampled paths per group."""
    from hioc.estimators.maxent import group_demonstrations

    rng = np.random.default_rng(seed)
    demos = []
    w = np.array([2.0, 1.0, 1.5])
    for _ in range(n_graphs):
        feats = rng.uniform(0.2, 1.0, (side, side, 3))
        feats[..., 0] = 1.0
        g = hioc.Graph.from_grid((side, side), feats, connectivity=4)
        costs = g.edge_costs(w)
        for goal in rng.choice(np.arange(1, side * side), size=goals, replace=False):
            paths = hioc.sample_paths(g, costs, 0, int(goal), 2, rng)
            demos += [hioc.Demonstration(g, p) for p in paths]
    return group_demonstrations(demos)


_W = np.array([1.5, 0.7, 1.2])


def _noop(x: int) -> int:
    return x


def _pid() -> int:
    time.sleep(0.05)  # long enough that every process of the pool takes one
    return os.getpid()


def _fork_context():
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def _ceiling_child(groups, n, k, barrier, queue) -> None:
    limit_threads(1)
    grouped_objective(_W, groups, n, 0.0, None, 1e-10)  # caches warm, kernels loaded
    barrier.wait()
    walls, cpus = [], []
    for _ in range(k):
        c0, t0 = time.thread_time(), time.perf_counter()
        grouped_objective(_W, groups, n, 0.0, None, 1e-10)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.thread_time() - c0)
    queue.put((float(np.median(walls)), float(np.median(cpus))))


def _serial_server(sets, conn) -> None:
    """A process of its own for the serial baseline: evaluates ``sets[key]`` at ``w`` on request
    and answers ``(wall seconds, CPU seconds, (loss, grad))``; stops on None."""
    limit_threads(1)
    while True:
        request = conn.recv()
        if request is None:
            return
        key, w = request
        groups, n = sets[key]
        c0, t0 = time.thread_time(), time.perf_counter()
        out = grouped_objective(w, groups, n, 0.0, None, 1e-10)
        conn.send((time.perf_counter() - t0, time.thread_time() - c0, out))


class _SerialProcess:
    """The serial baseline in a process forked before any pool or cluster exists: one thread, and
    no scheduler or client threads beside it (a Dask client's event loop in the measuring process
    would take the GIL from the evaluation now and then)."""

    def __init__(self, ctx, sets) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serial_server, args=(sets, child), daemon=True)
        self.proc.start()
        child.close()

    def evaluator(self, key: str):
        def fun(w):
            self.conn.send((key, w))
            wall, cpu, out = self.conn.recv()
            fun.last = (wall, cpu)
            return out

        return fun

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)
        self.proc.join(timeout=30)


def _ceiling(groups, n: int, k: int, workers: int, rounds: int = 2) -> dict[str, float]:
    """Median per-evaluation wall / CPU seconds of the serial objective in one process alone and in
    ``workers`` independent processes at once (``rounds`` times each, alternating)."""
    ctx = _fork_context()
    got: dict[str, list] = {"alone": [], "together": []}
    for _ in range(rounds):
        for m, label in ((1, "alone"), (workers, "together")):
            queue, barrier = ctx.Queue(), ctx.Barrier(m)
            procs = [
                ctx.Process(target=_ceiling_child, args=(groups, n, k, barrier, queue))
                for _ in range(m)
            ]
            for p in procs:
                p.start()
            got[label] += [queue.get(timeout=600) for _ in procs]
            for p in procs:
                p.join()
    out = {}
    for label, values in got.items():
        out[f"{label}_ms"] = 1000 * float(np.median([v[0] for v in values]))
        out[f"cpu_{label}_ms"] = 1000 * float(np.median([v[1] for v in values]))
    return out


def _process_cpu(pids) -> float:
    """Summed CPU seconds of the processes ``pids`` so far (0.0 without psutil)."""
    try:
        import psutil
    except ImportError:
        return 0.0
    total = 0.0
    for pid in pids:
        with contextlib.suppress(psutil.Error):
            t = psutil.Process(pid).cpu_times()
            total += t.user + t.system
    return total


class _Timed:
    """One objective under test: ``fun`` (an evaluation of ``_W``), with, per timed call, its wall
    and this process's CPU seconds, and, for an executor, the workers' task seconds and the CPU
    seconds of their processes (``pids``)."""

    def __init__(self, fun, ex: ClusterExecutor | None = None, pids=()) -> None:
        self.fun, self.ex, self.pids = fun, ex, list(pids)
        self.walls, self.client, self.busiest, self.task_cpu = [], [], [], []
        self.worker_cpu, self.out = 0.0, None

    def warm_up(self) -> None:
        """Evaluate until six evaluations in a row ship no chunk: every worker process then holds
        every chunk it is likely to be handed (an executor does not say which process runs what)."""
        self.fun(_W)
        task = getattr(self.fun, "task", None)
        quiet = 0
        for _ in range(40 if task is not None else 0):
            before = task.n_shipped
            self.fun(_W)
            quiet = quiet + 1 if task.n_shipped == before else 0
            if quiet == 6:
                break
        self.shipped = task.n_shipped if task is not None else 0
        if self.ex is not None:
            self.ex.take_shares()

    def __call__(self) -> None:
        p0 = _process_cpu(self.pids)
        c0, t0 = time.process_time(), time.perf_counter()
        self.out = self.fun(_W)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        wall, cpu = getattr(self.fun, "last", (wall, cpu))  # measured where it ran
        self.walls.append(wall)
        self.client.append(cpu)
        self.worker_cpu += _process_cpu(self.pids) - p0
        if self.ex is not None:
            shares = self.ex.take_shares()
            self.busiest.append(max(v["seconds"] for v in shares.values()))
            self.task_cpu.append([v["cpu_seconds"] for v in shares.values()])

    @property
    def wall(self) -> float:
        return float(np.median(self.walls))

    def row(self, serial: _Timed) -> dict[str, Any]:
        k = len(self.walls)
        tasks = float(np.mean([sum(c) for c in self.task_cpu]))
        return {
            "ms": 1000 * self.wall, "speedup": serial.wall / self.wall,
            "work_ratio": tasks / float(np.median(serial.client)),
            "client_cpu_ms": 1000 * float(np.median(self.client)),
            "worker_task_cpu_ms": 1000 * tasks,
            "busiest_worker_task_cpu_ms": 1000 * float(np.median([max(c) for c in self.task_cpu])),
            "worker_cpu_outside_tasks_ms": (
                1000 * (self.worker_cpu / k - tasks) if self.worker_cpu else None
            ),
            "outside_tasks_ms": 1000 * float(np.median(np.subtract(self.walls, self.busiest))),
            "reshipped_chunks": self.fun.task.n_shipped - self.shipped,
        }  # fmt: skip


def _interleaved(timed: dict[str, _Timed], k: int) -> None:
    """``k`` rounds of one evaluation of each, in turn: all of them see the same machine."""
    for t in timed.values():
        t.warm_up()
    for _ in range(k):
        for t in timed.values():
            t()


def _check(got, ref, name: str) -> float:
    diff = float(np.abs(got[1] - ref[1]).max())
    if abs(got[0] - ref[0]) > 1e-10 * max(1.0, abs(ref[0])) or diff > 1e-10:
        raise AssertionError(f"the {name} objective differs from the serial one")
    return diff


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Run the benchmark (needs dask.distributed: ``pip install hioc[distributed]``)."""
    k, nw = config.evaluations, config.workers
    n_chunks = nw * config.chunks_per_worker
    result = BenchResult(
        "parallel",
        f"MaxEnt objective over {config.n_graphs * config.goals} (graph, goal) groups on {nw} "
        "local workers (a process pool, a Dask LocalCluster) vs one process",
        config,
        progress=progress,
    )
    load0 = load_average()
    sets = {
        "big": many_groups(config.n_graphs, config.side, config.goals, config.seed),
        "small": many_groups(config.n_graphs, config.small_side, config.goals, config.seed),
    }
    demos = {key: sum(int(s.sum()) for _, _, s, _ in g) for key, g in sets.items()}
    ceil = _ceiling(sets["big"], demos["big"], k, nw)  # first: it forks this process
    ceiling_speedup = nw * ceil["alone_ms"] / ceil["together_ms"]
    baseline = _SerialProcess(_fork_context(), {key: (g, demos[key]) for key, g in sets.items()})
    pool = process_pool(nw)  # its processes start (fork) before the cluster's threads do
    pool_pids = sorted({f.result() for f in [pool.submit(_pid) for _ in range(4 * nw)]})
    cluster, client = local_cluster(nw)
    timed: dict[str, dict[str, _Timed]] = {}
    noop: dict[str, float] = {}
    try:
        executors = {
            "pool": (ClusterExecutor(pool), pool_pids),
            "dask": (
                ClusterExecutor(client.get_executor()),
                sorted(client.run(os.getpid).values()),
            ),
        }
        for key, groups in sets.items():
            n = demos[key]
            timed[key] = {"serial": _Timed(baseline.evaluator(key))}
            for name, (ex, pids) in executors.items():
                fun = parallel_objective(ex, groups, n, 0.0, None, 1e-10, n_chunks=n_chunks)
                timed[key][name] = _Timed(fun, ex, pids)
            _interleaved(timed[key], k)
        for name, (ex, _) in executors.items():
            times = []
            for _ in range(k):
                t0 = time.perf_counter()
                [f.result() for f in [ex.submit(_noop, i) for i in range(n_chunks)]]
                times.append(time.perf_counter() - t0)
            noop[name] = 1000 * float(np.median(times))
    finally:
        baseline.close()
        pool.shutdown()
        client.close()
        cluster.close()
    big, small = timed["big"], timed["small"]
    serial = big["serial"]
    result.add(
        "serial", groups=len(sets["big"]), nodes_per_graph=config.side**2,
        edges_per_graph=sets["big"][0][0].n_edges, threads=1, ms=1000 * serial.wall,
        cpu_ms=1000 * float(np.median(serial.client)),
    )  # fmt: skip
    result.add(
        "ceiling", processes=nw, **ceil, slowdown=ceil["together_ms"] / ceil["alone_ms"] - 1,
        cpu_slowdown=ceil["cpu_together_ms"] / ceil["cpu_alone_ms"] - 1,
        ceiling_speedup=ceiling_speedup,
    )  # fmt: skip
    for name in ("pool", "dask"):
        row = big[name].row(serial)
        result.add(
            name, workers=nw, chunks=n_chunks, **row,
            of_ceiling=row["speedup"] / ceiling_speedup,
            max_abs_difference=_check(big[name].out, serial.out, name),
        )  # fmt: skip
    overhead = {"groups": len(sets["small"]), "nodes_per_graph": config.small_side**2,
                "serial_ms": 1000 * small["serial"].wall}  # fmt: skip
    for name in ("pool", "dask"):
        _check(small[name].out, small["serial"].out, name)
        row = small[name].row(small["serial"])
        overhead[f"{name}_ms"] = row["ms"]
        overhead[f"{name}_round_trip_ms"] = row["outside_tasks_ms"]
        overhead[f"{name}_client_cpu_ms"] = row["client_cpu_ms"]
        overhead[f"{name}_noop_round_trip_ms"] = noop[name]
    result.add("overhead", **overhead)
    speedups = {name: result.row(name)["speedup"] for name in ("pool", "dask")}
    trips = [overhead["pool_round_trip_ms"], overhead["dask_round_trip_ms"]]
    result.add(
        "summary", pool_speedup=speedups["pool"], dask_speedup=speedups["dask"],
        ceiling_speedup=ceiling_speedup, target_speedup=1.6,
        pool_meets_target=speedups["pool"] >= 1.6, dask_meets_target=speedups["dask"] >= 1.6,
        ceiling_allows_target=ceiling_speedup >= 1.6, round_trip_ms=max(trips),
        target_round_trip_ms=50.0, round_trip_met=max(trips) < 50,
    )  # fmt: skip
    result.add(
        "machine", cores=os.cpu_count(), load_before=load0, load_after=load_average(),
        autogroup=_autogroup(), peak_rss_mb=peak_rss_mb(),
    )  # fmt: skip
    return result


def _autogroup() -> str | None:
    """This process's scheduling group and its nice (Linux with ``sched_autogroup_enabled``):
    there, ``nice`` weighs processes against others of their session only, and every session
    gets an equal share of the cores whatever the nice of its processes (docs/benchmarks.md)."""
    try:
        with open("/proc/self/autogroup") as f:
            return f.read().strip()
    except OSError:
        return None
