"""Evaluating a sum over groups on any :class:`concurrent.futures.Executor`, shipping each group once.

An objective that is a sum over groups (MaxEnt over (graph, goal) pairs, ...) is split into
contiguous chunks of groups. :class:`ChunkedTask` ships every chunk to the executor's workers with
its first task only: a worker keeps the chunks it has received in a per-process cache keyed by a
token of the fit, so later evaluations send just the chunk's index and the small per-evaluation
arguments (the weights). A worker that has not seen a chunk (another process of the pool, or a
restarted one) answers "missing" and gets the chunk with a second task. Any executor works: a
``ProcessPoolExecutor``, a ``ThreadPoolExecutor``, or a Dask cluster's ``Client.get_executor()``.

Results come back in chunk order whatever the order the workers finish in, so a caller that sums
them in that order gets a result independent of the scheduling.

What a worker holds: the chunks of the last :data:`CACHE_FITS` fits it took part in (a fit's
chunks are forgotten when newer fits push them out), or what ``build`` made of them on arrival
(e.g. a compiled ``DecisionSet``). Over a fit, a process may end up holding every chunk (an
executor does not say which worker runs which task), i.e. the whole dataset.

Every task reports who ran it and for how long; a :class:`ClusterExecutor` (what
:func:`open_executor` returns for ``--workers N`` / ``--scheduler ADDRESS``) adds these up into
the workers' share of every optimiser iteration. See ``docs/distributed.md``.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np

__all__ = [
    "CACHE_FITS",
    "CHUNKS_PER_WORKER",
    "DASK_QUIET",
    "ChunkedTask",
    "ClusterExecutor",
    "check_cluster_fields",
    "default_chunks",
    "executor_workers",
    "fit_callback",
    "limit_threads",
    "local_cluster",
    "map_in_order",
    "open_executor",
    "process_pool",
    "split_contiguous",
    "summed_terms",
    "thread_environment",
]

CACHE_FITS = 4
"""How many fits' chunks a worker process keeps."""

_MISSING = "hioc.parallel: chunk missing"
_CACHE: OrderedDict[str, dict[int, Any]] = OrderedDict()  # token -> {chunk index: chunk}


def _worker_name() -> str:
    """This process's name for the workers' share: the Dask worker's address, else host:pid."""
    if "distributed" in sys.modules:
        try:
            return str(sys.modules["distributed"].get_worker().address)
        except (ValueError, AttributeError):
            pass
    name = f"{socket.gethostname()}:{os.getpid()}"
    thread = threading.current_thread()
    return name if thread is threading.main_thread() else f"{name}/{thread.name}"


def _run(
    token: str,
    index: int,
    chunk: Any,
    task: Callable[..., Any],
    args: tuple[Any, ...],
    build: Callable[[Any], Any] | None = None,
    call: int = 0,
) -> Any:
    """Worker side: ``task(state, *args)`` with ``state = build(chunk)`` (or the chunk itself),
    from this process's cache when the chunk is not shipped. Returns ``(worker, seconds,
    cpu_seconds, result)``
    or the "missing" marker. (``call`` numbers the submissions, so that a Dask client with
    ``pure=True`` never merges two of them.)"""
    t0, c0 = time.perf_counter(), time.thread_time()
    if chunk is None:
        chunks = _CACHE.get(token)
        if chunks is None or index not in chunks:
            return _MISSING
        state = chunks[index]
        _CACHE.move_to_end(token)
    else:
        state = chunk if build is None else build(chunk)
        _CACHE.setdefault(token, {})[index] = state
        _CACHE.move_to_end(token)
        while len(_CACHE) > CACHE_FITS:
            _CACHE.popitem(last=False)
    result = _pack(task(state, *args))
    return _worker_name(), time.perf_counter() - t0, time.thread_time() - c0, result


_PACKED = "hioc.parallel: packed terms"


def _pack(result: Any) -> Any:
    """A list of ``(loss, gradient)`` terms as one ``(terms, 1 + d)`` float64 array (tagged).

    One array crosses the wire in one frame, where a list of small arrays costs Dask a frame and a
    serializer call per array (~10 ms of the round trip per evaluation for 32 terms on 2 cores).
    The numbers are copied, not rounded: unpacked, the terms are bit for bit the same. Anything
    else (None, other shapes or types) goes as it is.
    """
    if not isinstance(result, list) or not result:
        return result
    d = None
    for term in result:
        if not (isinstance(term, tuple) and len(term) == 2):
            return result
        loss, grad = term
        if not (
            isinstance(loss, float)
            and isinstance(grad, np.ndarray)
            and grad.dtype == np.float64
            and grad.ndim == 1
            and (d is None or grad.size == d)
        ):
            return result
        d = grad.size
    packed = np.empty((len(result), 1 + d))
    for i, (loss, grad) in enumerate(result):
        packed[i, 0] = loss
        packed[i, 1:] = grad
    return (_PACKED, packed)


def _unpack(result: Any) -> Any:
    if isinstance(result, tuple) and len(result) == 2 and isinstance(result[0], str):
        if result[0] == _PACKED:
            return [(float(row[0]), row[1:].copy()) for row in result[1]]
    return result


class ChunkedTask:
    """``task(state, *args)`` over fixed chunks on ``executor``, each chunk shipped once per worker.

    Parameters
    ----------
    executor : concurrent.futures.Executor
    task : callable ``(state, *args) -> result``
        A module-level function (it is pickled by reference for process pools).
    chunks : sequence
        The chunks (picklable, compact descriptions); shipped with the first evaluation and to
        workers that lack them.
    build : callable ``chunk -> state``, optional
        Run on the worker when a chunk arrives; the worker keeps ``state`` (e.g. a compiled
        ``DecisionSet`` built from the shipped arrays) instead of the chunk. Module-level.

    Attributes
    ----------
    n_shipped : int
        Chunks sent so far (the first evaluation, then misses).
    last_tasks : list of (worker, seconds, cpu_seconds)
        Who ran each chunk of the last evaluation, for how long (wall), and the CPU time of the
        thread that ran it (in chunk order).
    """

    def __init__(
        self,
        executor: Executor,
        task: Callable[..., Any],
        chunks: Sequence[Any],
        build: Callable[[Any], Any] | None = None,
    ) -> None:
        self.executor = executor
        self.task = task
        self.chunks = list(chunks)
        self.build = build
        self.token = uuid.uuid4().hex
        self._shipped = False
        self._calls = 0
        self.n_shipped = 0
        self.last_tasks: list[tuple[str, float, float]] = []

    def _submit(self, index: int, chunk: Any, args: tuple[Any, ...]) -> Any:
        self._calls += 1
        return self.executor.submit(
            _run, self.token, index, chunk, self.task, args, self.build, self._calls
        )

    def map(self, *args: Any) -> list[Any]:
        """``[task(state_i, *args) for every chunk i]``, evaluated on the executor, in chunk order."""
        ship = not self._shipped
        futures = [self._submit(i, c if ship else None, args) for i, c in enumerate(self.chunks)]
        self.n_shipped += len(self.chunks) if ship else 0
        self._shipped = True
        answers = [f.result() for f in futures]
        missing = [i for i, r in enumerate(answers) if isinstance(r, str) and r == _MISSING]
        retries = {i: self._submit(i, self.chunks[i], args) for i in missing}
        self.n_shipped += len(missing)
        for i, f in retries.items():
            answers[i] = f.result()
        self.last_tasks = [(worker, wall, cpu) for worker, wall, cpu, _ in answers]
        record = getattr(self.executor, "record_tasks", None)
        if record is not None:
            record(self.last_tasks)
        return [_unpack(result) for *_, result in answers]


def executor_workers(executor: Executor) -> int | None:
    """How many tasks ``executor`` runs at once, where it says (process / thread pools, Dask)."""
    inner = getattr(executor, "inner", None)
    if inner is not None:
        return executor_workers(inner)
    client = getattr(executor, "_client", None)
    if client is not None and hasattr(client, "nthreads"):
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:  # a client that cannot answer: fall back to the default
            return None
    n = getattr(executor, "_max_workers", None)
    return int(n) if isinstance(n, int) else None


CHUNKS_PER_WORKER = 1
"""Chunks an objective is split into per worker. One: every task costs the caller, the scheduler
and the worker a few ms, and on 2 cores (``hioc bench parallel``, docs/benchmarks.md) one chunk per
worker gave 1.6-1.9x the serial throughput on a process pool where two gave 1.2-1.4x: with two,
the executor often hands one process three of the four chunks. (A worker slowed down by other work
on its core then holds the evaluation back; several chunks per worker would let the others take
over part of its share, at that price.)"""


def default_chunks(executor: Executor, n_groups: int) -> int:
    """Chunks for ``n_groups`` groups: :data:`CHUNKS_PER_WORKER` per worker, at most one per group;
    8 where the executor does not say how many workers it has."""
    n = executor_workers(executor)
    return max(1, min(n_groups, 8 if n is None else CHUNKS_PER_WORKER * n))


def summed_terms(task: ChunkedTask, w: np.ndarray, *args: Any) -> tuple[float, np.ndarray] | None:
    """Sum the ``(loss, grad)`` terms that ``task.map(w, *args)`` returns, in chunk order.

    Each chunk answers a list of ``(loss, grad)`` pairs (one per group) or None (outside the
    model's domain); the sum runs over chunks, then groups, in order, so the result does not
    depend on which worker finished first. None if any chunk answered None.
    """
    loss = 0.0
    grad = np.zeros_like(w)
    for terms in task.map(w, *args):
        if terms is None:
            return None
        for part_loss, part_grad in terms:
            loss += part_loss
            grad += part_grad
    return loss, grad


def map_in_order(
    fn: Callable[..., Any],
    calls: Sequence[tuple[Any, ...]],
    executor: Executor | None = None,
    *,
    done: Callable[[], Any] | None = None,
) -> list[Any]:
    """``[fn(*call) for call in calls]``, one task a call on ``executor`` (None: here, in turn).

    Every call is submitted before the first result is awaited; the results come back in the
    order of ``calls`` whatever order the workers finish in. ``done()`` runs after each result
    (a progress bar's update). A task's exception is raised here, as the serial loop would.
    """
    out = []
    if executor is None:
        for call in calls:
            out.append(fn(*call))
            if done is not None:
                done()
        return out
    futures = [executor.submit(fn, *call) for call in calls]
    for future in futures:
        out.append(future.result())
        if done is not None:
            done()
    return out


def split_contiguous(sizes: Sequence[float], n_chunks: int) -> list[range]:
    """Split ``range(len(sizes))`` into at most ``n_chunks`` contiguous ranges of similar total size."""
    n = len(sizes)
    n_chunks = max(1, min(n_chunks, n))
    weights = [float(s) for s in sizes] if sum(sizes) > 0 else [1.0] * n
    total = sum(weights)
    out, start, acc = [], 0, 0.0
    for i, s in enumerate(weights):
        acc += s
        if acc >= total * (len(out) + 1) / n_chunks and len(out) < n_chunks - 1:
            out.append(range(start, i + 1))
            start = i + 1
    if start < n:
        out.append(range(start, n))
    return out


class ClusterExecutor(Executor):
    """An executor that runs on ``inner`` and keeps the workers' share of every evaluation.

    Built by :func:`open_executor` (a Dask ``LocalCluster``, an existing scheduler, or a process
    pool); any executor can be wrapped. :class:`ChunkedTask` reports who ran each task and for how
    long; :meth:`take_shares` gives the totals since its last call, and :meth:`progress_callback`
    turns them into one line per optimiser record, kept in :attr:`iterations`. Shutting it down
    (or leaving its ``with`` block) closes what :func:`open_executor` opened.

    Attributes
    ----------
    inner : concurrent.futures.Executor
    iterations : list of dict
        One entry per record seen by a :meth:`progress_callback`: ``stage``, ``iteration``,
        ``loss`` and ``workers`` (worker -> ``{"tasks", "seconds", "cpu_seconds", "share"}``).
    description : str
        What it runs on, in words.
    """

    def __init__(
        self, inner: Executor, *, close: Sequence[Any] = (), description: str = ""
    ) -> None:
        self.inner = inner
        self.description = description or type(inner).__name__
        self.iterations: list[dict[str, Any]] = []
        self._close = list(close)
        self._lock = threading.Lock()
        self._pending: dict[str, list[float]] = {}
        self._totals: dict[str, list[float]] = {}

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any:
        return self.inner.submit(fn, *args, **kwargs)

    def record_tasks(self, tasks: Sequence[tuple[str, float, float]]) -> None:
        """Add ``(worker, seconds, cpu_seconds)`` of finished tasks to the running totals."""
        with self._lock:
            for worker, seconds, cpu in tasks:
                for book in (self._pending, self._totals):
                    entry = book.setdefault(worker, [0, 0.0, 0.0])
                    entry[0] += 1
                    entry[1] += float(seconds)
                    entry[2] += float(cpu)

    @staticmethod
    def _shares(book: dict[str, list[float]]) -> dict[str, dict[str, float]]:
        total = sum(s for _, s, _ in book.values()) or 1.0
        return {
            w: {"tasks": int(n), "seconds": s, "cpu_seconds": c, "share": s / total}
            for w, (n, s, c) in sorted(book.items())
        }

    def take_shares(self) -> dict[str, dict[str, float]]:
        """Per worker since the last call: tasks, task-seconds, CPU seconds and share of the
        task-seconds."""
        with self._lock:
            pending, self._pending = self._pending, {}
        return self._shares(pending)

    def totals(self) -> dict[str, dict[str, float]]:
        """As :meth:`take_shares`, over everything this executor ran."""
        with self._lock:
            return self._shares({k: list(v) for k, v in self._totals.items()})

    def progress_callback(
        self, *, enabled: bool = True, label: str = "", stream: Any = None
    ) -> Callable[[Any, dict[str, Any]], None]:
        """A fit callback ``(model, record)`` that logs every record with the workers' share.

        Appends to :attr:`iterations`; with ``enabled``, also writes one line per record to
        ``stream`` (default stderr), e.g. ``fit 3: loss 1.2345 | 127.0.0.1:4001 52% (8),
        127.0.0.1:4002 48% (8)``.
        """

        def callback(model: Any, record: dict[str, Any]) -> None:
            shares = self.take_shares()
            entry = {
                "stage": record.get("stage"), "iteration": record.get("iteration"),
                "loss": record.get("loss"), "workers": shares,
            }  # fmt: skip
            self.iterations.append(entry)
            if enabled:
                parts = ", ".join(f"{w} {v['share']:.0%} ({v['tasks']})" for w, v in shares.items())
                head = f"{label} " if label else ""
                print(
                    f"{head}{entry['stage']} {entry['iteration']}: loss {entry['loss']:.6g} | "
                    f"{parts or 'no tasks'}",
                    file=stream if stream is not None else sys.stderr,
                    flush=True,
                )

        return callback

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        try:
            self.inner.shutdown(wait=wait, cancel_futures=cancel_futures)
        except TypeError:  # Dask's ClientExecutor takes no cancel_futures
            self.inner.shutdown(wait=wait)
        while self._close:
            self._close.pop().close()


def thread_environment(threads: int = 1) -> dict[str, str]:
    """Environment variables that cap a worker process's compute threads at ``threads``: numba's
    (``NUMBA_NUM_THREADS``) and the BLAS / OpenMP pools'. A worker process per core with one thread
    each: threads of one process that share a core with another worker only wait for each other."""
    n = str(int(threads))
    return {
        "NUMBA_NUM_THREADS": n, "OMP_NUM_THREADS": n, "MKL_NUM_THREADS": n,
        "OPENBLAS_NUM_THREADS": n,
    }  # fmt: skip


def limit_threads(threads: int = 1) -> None:
    """Cap this process's numba threads and (with threadpoolctl installed) its BLAS / OpenMP
    threads at ``threads``: what :func:`thread_environment` does for a process that has already
    imported them (the initializer of :func:`process_pool`, a serial baseline)."""
    import numba

    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(int(threads))


DASK_QUIET = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.disk": False,
}
"""Dask settings of :func:`local_cluster`: no statistical profiler on the workers (it samples the
task thread's stack every 10 ms) and a system monitor (psutil readings of CPU, memory, disk and
network) every 5 s instead of every 0.5 s, without the disk counters. On a small machine the
workers, the scheduler and the client share the cores the tasks run on: measured on 2 cores
(docs/benchmarks.md, ``hioc bench parallel``), these took the largest part of the CPU time that a
LocalCluster spends outside the tasks. Nothing here changes what is computed or how tasks are
scheduled."""


def local_cluster(workers: int, threads_per_worker: int = 1) -> tuple[Any, Any]:
    """A Dask ``LocalCluster`` of ``workers`` processes and a ``Client`` of it, set up for
    compute-bound tasks on a machine the cluster has to itself: ``threads_per_worker`` threads per
    process, the same cap on numba / BLAS threads in the workers' environment
    (:func:`thread_environment`), :data:`DASK_QUIET`, no dashboard. Close both when done."""
    import dask
    import distributed

    with dask.config.set(DASK_QUIET):
        cluster = distributed.LocalCluster(
            n_workers=workers, threads_per_worker=threads_per_worker, processes=True,
            dashboard_address=None, env=thread_environment(threads_per_worker),
        )  # fmt: skip
        try:
            client = distributed.Client(cluster)
        except BaseException:
            cluster.close()
            raise
    return cluster, client


def process_pool(workers: int, threads_per_worker: int = 1) -> Executor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes, each capped at ``threads_per_worker``
    numba / BLAS threads (:func:`limit_threads`). Lighter than a Dask cluster (no scheduler, no
    per-worker event loop), but a process that dies breaks the pool for good."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, initializer=limit_threads, initargs=(threads_per_worker,))


def open_executor(
    *, scheduler: str | None = None, workers: int = 0, threads_per_worker: int = 1
) -> ClusterExecutor | None:
    """The executor the ``--scheduler ADDRESS`` / ``--workers N`` options ask for (None: serial).

    Parameters
    ----------
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); its workers run the tasks.
        Scenes read from disk must be at the same path on every worker (a shared file system).
    workers : int
        Start a Dask ``LocalCluster`` of this many worker processes (``threads_per_worker``
        threads each, :func:`local_cluster`) on this machine; without dask installed, a
        ``ProcessPoolExecutor`` of ``workers`` processes instead (:func:`process_pool`; no
        restarts of dead workers).

    Raises
    ------
    InvalidParameterError
        Both given, a negative count, or a scheduler address without dask installed.
    """
    from hioc.errors import InvalidParameterError

    if scheduler and workers:
        raise InvalidParameterError(
            f"give --scheduler ({scheduler!r}) or --workers ({workers}), not both: a scheduler "
            "brings its own workers."
        )
    if not isinstance(workers, int) or workers < 0:
        raise InvalidParameterError(f"workers must be an int >= 0; got {workers!r}.")
    if not scheduler and not workers:
        return None
    try:
        import distributed
    except ImportError:
        if scheduler:
            raise InvalidParameterError(
                f"--scheduler {scheduler!r} needs Dask: pip install 'hioc[distributed]'."
            ) from None
        return ClusterExecutor(
            process_pool(workers, threads_per_worker),
            description=f"ProcessPoolExecutor({workers})",
        )
    if scheduler:
        client = distributed.Client(scheduler)
        return ClusterExecutor(
            client.get_executor(), close=[client], description=f"Dask scheduler {scheduler}"
        )
    cluster, client = local_cluster(workers, threads_per_worker)
    return ClusterExecutor(
        client.get_executor(),
        close=[cluster, client],
        description=f"Dask LocalCluster ({workers} worker processes x {threads_per_worker} thread)",
    )


def fit_callback(executor: Any, progress: bool, label: str = "") -> Any:
    """The per-record log with the workers' share for a fit on ``executor`` (a
    :class:`ClusterExecutor`), or None for a serial fit or another executor."""
    if isinstance(executor, ClusterExecutor):
        return executor.progress_callback(enabled=progress, label=label)
    return None


def check_cluster_fields(owner: str, scheduler: Any, workers: Any) -> None:
    """Validate the ``scheduler`` / ``workers`` fields of an experiment's Config."""
    from hioc._validation import check_param
    from hioc.errors import InvalidParameterError

    check_param(owner, "workers", workers, int, 0, None, closed="left")
    check_param(owner, "scheduler", scheduler, str, allow_none=True)
    if scheduler and workers:
        raise InvalidParameterError(
            f"{owner}: give scheduler ({scheduler!r}) or workers ({workers}), not both: a "
            "scheduler brings its own workers."
        )
