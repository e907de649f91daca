"""Shared test helpers: small random graphs and independent reference implementations.

Also how the suite runs in parallel (pytest-xdist, ``-n auto`` in the pyproject's addopts): one BLAS
thread per worker, and the tests that share one quick run of an experiment kept on one worker.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import strategies as st

import hioc

# --------------------------------------------------------------------------- running in parallel
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


# The folder of the workers' numba compile locks (made by the controller, read by the workers).
_NUMBA_LOCKS = "HIOC_TEST_NUMBA_LOCKS"


def pytest_configure(config: pytest.Config) -> None:
    """Under xdist, every worker process gets one BLAS / OpenMP thread (each core runs one worker;
    more threads only wait for each other). Set in the controller, before the workers start, so
    they (and the processes they start) inherit it. Numba keeps its threads: the kernels fall back
    to serial when the other cores are busy (hioc.planning.kernels.usable_threads), and the tests
    that force the threaded builds still run them on several threads.

    The workers also share their numba compiles (:func:`_share_numba_compiles`)."""
    if getattr(config.option, "numprocesses", None) and "PYTEST_XDIST_WORKER" not in os.environ:
        for var in _BLAS_THREADS:
            os.environ.setdefault(var, "1")
        if _NUMBA_LOCKS not in os.environ:
            os.environ[_NUMBA_LOCKS] = tempfile.mkdtemp(prefix="hioc-numba-locks-")
            config.add_cleanup(lambda: shutil.rmtree(os.environ.pop(_NUMBA_LOCKS), True))
    elif "PYTEST_XDIST_WORKER" in os.environ and os.environ.get(_NUMBA_LOCKS):
        _share_numba_compiles(Path(os.environ[_NUMBA_LOCKS]))


def _share_numba_compiles(lock_dir: Path) -> None:
    """Compile each disk-cached numba kernel in one xdist worker at a time, so that a kernel both
    workers need at the same moment is compiled once. On a fresh clone (no numba cache) the two
    workers compiled the same (kernel, signature) pairs now and then: 6 pairs, 6.5 of 46.7 CPU s
    of compiling, in a run of 2026-12-22 (``_scene_kernel`` alone 4 s, the quick runs of layered
    and the multi-scene cluster test calling it together); 0-3 pairs in others.

    ``Dispatcher.compile`` (numba's entry for a new signature, from a call or from compiling a
    caller) looks in the on-disk cache before compiling; wrapped here, it runs under an exclusive
    ``flock`` per kernel (one file per cache index in ``lock_dir``), so the second worker waits for
    the first one's compile and then loads it from the cache. What is compiled, and every result,
    is unchanged; a kernel without a disk cache, or a signature already loaded, takes no lock. A
    process takes a kernel's lock once (a second thread, or a compile nested in its own, goes
    straight on: numba's compiler lock orders those), and a deadlock would need kernels that call
    each other in a cycle."""
    import fcntl
    import hashlib
    import threading

    from numba.core import sigutils
    from numba.core.dispatcher import Dispatcher

    original = Dispatcher.compile
    held: set[str] = set()
    guard = threading.Lock()

    def compile(self, sig):
        cache_file = getattr(getattr(self, "_cache", None), "_cache_file", None)
        index = getattr(cache_file, "_index_path", None)  # None: no disk cache
        args, _ = sigutils.normalize_signature(sig)
        with guard:
            mine = index is not None and index not in held and tuple(args) not in self.overloads
            if mine:
                held.add(index)
        if not mine:
            return original(self, sig)
        try:
            with open(lock_dir / hashlib.sha1(index.encode()).hexdigest(), "a") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # released on close, or when the worker dies
                return original(self, sig)
        finally:
            with guard:
                held.discard(index)

    Dispatcher.compile = compile


def _xdist_group(item: pytest.Item) -> str | None:
    """The group of tests that must run on one worker, or None (any worker).

    The tests that read one experiment's quick run (the session fixture ``quick_run``) share it
    only within one process: tests/test_runs.py's run of ``reproduce NAME`` and the tests of
    tests/experiments/test_NAME.py go together (the run is computed once, not once a worker).
    Another test that reads a quick run names its group itself:
    ``@pytest.mark.xdist_group("quick-bench-NAME")``.
    """
    if "quick_run" not in getattr(item, "fixturenames", ()):
        return None
    marked = item.get_closest_marker("xdist_group")
    if marked is not None:
        return marked.args[0] if marked.args else marked.kwargs.get("name")
    entry = getattr(getattr(item, "callspec", None), "params", {}).get("entry")
    if entry is not None:
        return f"quick-{entry.command}-{entry.name}"
    stem = Path(str(item.fspath)).stem.removeprefix("test_").replace("_", "-")
    return f"quick-reproduce-{stem}"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the tests of one quick run (``--dist loadgroup``), and start the quick runs first:
    they are the longest tests, and a long test started last leaves the other worker idle."""
    grouped = set()
    for item in items:
        group = _xdist_group(item)
        if group is not None:
            if item.get_closest_marker("xdist_group") is None:
                item.add_marker(pytest.mark.xdist_group(group))
            grouped.add(item.nodeid)
    items.sort(key=lambda item: item.nodeid not in grouped)  # stable: collection order otherwise


def pytest_collection_finish(session: pytest.Session) -> None:
    """Python's cyclic garbage collector, tuned for a test run: everything alive after collection
    (the imported modules, the collected items) moves to a permanent generation no collection
    scans again (``gc.freeze``), and a young-generation collection runs every 20,000 net
    allocations instead of every 700. On four test files (gibbs, planning, nav2d, malformed; one
    process, numba warm) the collector took 1.5-2.0 of 20-27 CPU s as configured by default and
    0.9-1.0 of 18-19 CPU s so (2026-12-22). Cycles are still collected, only in larger batches."""
    import gc

    gc.collect()
    gc.freeze()
    gc.set_threshold(20_000, 10, 10)


def random_graph(rng: np.random.Generator, n: int, p: float, d: int = 2) -> hioc.Graph:
    """A random directed graph on ``n`` nodes (edge probability ``p``, no self-loops), ``d`` features."""
    mask = rng.random((n, n)) < p
    np.fill_diagonal(mask, False)
    tails, heads = np.nonzero(mask)
    feats = rng.uniform(0.1, 1.0, size=(tails.size, d))
    if tails.size == 0:  # keep at least one edge so the graph is usable
        tails, heads, feats = np.array([0]), np.array([n - 1]), np.ones((1, d))
    return hioc.Graph.from_edges(n, tails, heads, feats)


@st.composite
def small_graphs(draw, max_nodes: int = 6, d: int = 2):
    """Hypothesis strategy: (graph, seed) for a small random digraph."""
    seed = draw(st.integers(0, 2**31 - 1))
    n = draw(st.integers(2, max_nodes))
    p = draw(st.floats(0.3, 0.9))
    rng = np.random.default_rng(seed)
    return random_graph(rng, n, p, d), seed


def enumerate_paths(graph: hioc.Graph, start: int, goal: int, max_edges: int):
    """Every path start -> goal of at most ``max_edges`` edges that meets goal only at its end.

    Yields edge-id arrays (brute force; exponential, for tiny graphs only).
    """
    if start == goal:
        yield np.empty(0, dtype=np.int64)
        return
    stack = [(start, [])]
    while stack:
        node, edges = stack.pop()
        if len(edges) == max_edges:
            continue
        for e in range(graph.indptr[node], graph.indptr[node + 1]):
            t = int(graph.heads[e])
            path = [*edges, e]
            if t == goal:
                yield np.asarray(path, dtype=np.int64)
            else:
                stack.append((t, path))


def linear_partition(graph: hioc.Graph, costs: np.ndarray, goal: int):
    """Exact infinite-horizon partition functions by linear algebra (independent of the engine).

    Restricted to the nodes R that can reach the goal (the others have Z = 0). Returns
    ``(Z, G, rho)``: ``Z(s)`` (N,), the fundamental matrix ``G = (I - A)^-1`` (N, N, zero outside R)
    with ``A[s, t] = sum_{e=(s,t), s != goal} exp(-c_e)``, and the spectral radius of ``A`` on R.
    Z is finite exactly when ``rho < 1``.
    """
    n = graph.n_nodes
    A = np.zeros((n, n))
    for e in range(graph.n_edges):
        s, t = int(graph.tails[e]), int(graph.heads[e])
        if s != goal:
            A[s, t] += np.exp(-costs[e])
    # R: nodes with a path to the goal (transitive closure of the adjacency, reversed).
    reach = np.zeros(n, dtype=bool)
    reach[goal] = True
    for _ in range(n):
        reach |= (A[:, reach] > 0).any(axis=1)
    idx = np.flatnonzero(reach)
    sub = A[np.ix_(idx, idx)]
    rho = float(np.max(np.abs(np.linalg.eigvals(sub))))
    G = np.zeros((n, n))
    Z = np.zeros(n)
    if rho < 1.0:
        G[np.ix_(idx, idx)] = np.linalg.inv(np.eye(idx.size) - sub)
        Z = G[:, goal].copy()
    return Z, G, rho


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def quick_run():
    """``quick_run(command, name)``: the result of ``hioc COMMAND NAME --quick``, run once a session.

    tests/test_runs.py runs every registered name's quick config; the tests of one experiment that
    need its quick result share the same run through this fixture.
    """
    from hioc.runs import registry

    cache: dict[tuple[str, str], object] = {}

    def get(command: str, name: str):
        if (command, name) not in cache:
            cache[command, name] = registry.run(command, name, quick=True)
        return cache[command, name]

    return get


@pytest.fixture(scope="session")
def quick_written(quick_run, tmp_path_factory):
    """``quick_written(command, name)``: ``(result, out, paths)``, the quick run written once a
    session by ``result.write(out)`` to a new folder ``out`` (alone in its parent folder).

    tests/test_runs.py checks the writing of every quick run; the tests of one experiment that read
    its files read the same folder (writing the figures again would only repeat the same work).
    """
    cache: dict[tuple[str, str], tuple] = {}

    def get(command: str, name: str):
        if (command, name) not in cache:
            result = quick_run(command, name)
            out = tmp_path_factory.mktemp(f"{command}-{name}") / "out"
            cache[command, name] = (result, out, result.write(out))
        return cache[command, name]

    return get
