"""Where the test suite's CPU time goes (issue 8): a pytest plugin and its summary.

Not a test module (pytest collects ``test_*.py`` only). Load it by name, with tests/ on the path,
and give a folder for its records::

    HIOC_SUITE_PROFILE=/tmp/prof PYTHONPATH=tests python -m pytest -p suite_profile
    python tests/suite_profile.py /tmp/prof          # the summary

Every pytest process (the xdist workers, or the one process under ``-n 0``) writes
``cpu-PID.json``: for each test, the CPU seconds of the process itself and of the child processes
it reaped during the test (a LocalCluster's workers, a ``hioc`` subprocess), and the seconds spent
in numba compiles (``numba:compile`` events, outermost only, so a kernel compiled inside another's
compile is counted once), with each compiled (kernel, signature) pair, so that a pair compiled in
two workers shows.
"""

from __future__ import annotations

import collections
import json
import os
import resource
import sys
import time
from pathlib import Path

import pytest

_ENV = "HIOC_SUITE_PROFILE"
_tests: list[list] = []  # [nodeid, own CPU s, children's CPU s, compile s, start, end (epoch s)]
_compiles: list[list] = []  # [kernel, signature, CPU s, test nodeid]
_depth = [0]


def _cpu() -> tuple[float, float]:
    me, kids = (resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def _listen() -> None:
    from numba.core import event

    starts: list[float] = []

    class Compiles(event.Listener):
        def on_start(self, ev):
            starts.append(time.process_time())

        def on_end(self, ev):
            seconds = time.process_time() - starts.pop()
            if not starts:  # the outermost compile holds the nested ones' time
                fn = ev.data["dispatcher"].py_func
                test = os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" (", 1)[0]
                _compiles.append([f"{fn.__module__}.{fn.__qualname__}", str(ev.data["args"]),
                                  seconds, test])  # fmt: skip

    event.register("numba:compile", Compiles())


def pytest_configure(config: pytest.Config) -> None:
    if os.environ.get(_ENV):
        _listen()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem):
    if not os.environ.get(_ENV):
        yield
        return
    me, kids = _cpu()
    n, start = len(_compiles), time.time()
    yield
    me2, kids2 = _cpu()
    _tests.append([item.nodeid, me2 - me, kids2 - kids, sum(c[2] for c in _compiles[n:]), start,
                   time.time()])  # fmt: skip


def pytest_sessionfinish(session: pytest.Session) -> None:
    folder = os.environ.get(_ENV)
    if folder and _tests:
        record = {"worker": os.environ.get("PYTEST_XDIST_WORKER", "main"), "total": _cpu(),
                  "tests": _tests, "compiles": _compiles}  # fmt: skip
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / f"cpu-{os.getpid()}.json").write_text(json.dumps(record))


def summary(folder: str | Path, top: int = 30) -> str:
    """Per worker, per test file and for the ``top`` costliest tests: CPU seconds and compiling."""
    records = [json.loads(p.read_text()) for p in sorted(Path(folder).glob("cpu-*.json"))]
    lines = []
    first = min(r["tests"][0][4] for r in records)
    for r in records:
        own = sum(t[1] for t in r["tests"])
        lines.append(
            f"{r['worker']}: {len(r['tests'])} tests, {own:.1f} CPU s in tests + "
            f"{sum(t[2] for t in r['tests']):.1f} in their children, {r['total'][0] - own:.1f} "
            f"outside tests, {sum(c[2] for c in r['compiles']):.1f} compiling "
            f"({len(r['compiles'])} kernel-signature pairs); tests from "
            f"{r['tests'][0][4] - first:.1f} s to {r['tests'][-1][5] - first:.1f} s"
        )
    where = collections.defaultdict(set)
    for r in records:
        for kernel, sig, _, _ in r["compiles"]:
            where[kernel, sig].add(r["worker"])
    twice = [k for k, w in where.items() if len(w) > 1]
    lines.append(f"{len(where)} distinct pairs, {len(twice)} compiled in more than one worker")
    files: collections.Counter = collections.Counter()
    tests = [(t[1] + t[2], t[3], t[0]) for r in records for t in r["tests"]]
    for cpu, _, nodeid in tests:
        files[nodeid.split("::")[0]] += cpu
    lines.append(f"CPU s by file (all tests {sum(files.values()):.1f}):")
    lines += [f"  {cpu:6.1f}  {name}" for name, cpu in files.most_common(top)]
    lines.append("costliest tests (CPU s incl. children, of it compiling):")
    lines += [f"  {c:6.2f} {k:6.2f}  {n}" for c, k, n in sorted(tests, reverse=True)[:top]]
    return "\n".join(lines)


if __name__ == "__main__":
    print(summary(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 30))
