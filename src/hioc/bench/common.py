"""What the benchmarks share: timing with memory, peak resident memory, and a result of rows.

A benchmark measures a ratio against a baseline timed in the same run (the machine is shared and
noisy), states the problem size, and reports peak memory: the tracemalloc peak of a timed call
(numpy's buffers included) and the process's maximum resident set size.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from hioc.runs.protocol import RunResult, markdown_table, to_jsonable

__all__ = ["BenchResult", "Timing", "load_average", "peak_rss_mb", "timed"]


@dataclass(frozen=True)
class Timing:
    """One measured call.

    Attributes
    ----------
    result : Any
        What the (last) call returned.
    seconds : float
        Best wall time of the repeats.
    cpu_seconds : float
        Process CPU time (all threads) of the best repeat.
    peak_mb : float or None
        tracemalloc's peak during one extra, traced call (MiB); None unless asked for.
    """

    result: Any
    seconds: float
    cpu_seconds: float
    peak_mb: float | None = None


def timed(fn: Callable[[], Any], *, repeats: int = 1, trace_memory: bool = False) -> Timing:
    """Time ``fn()``: the best of ``repeats`` untraced calls, then one traced call for the peak.

    Tracing slows numpy allocation down, so the seconds come from the untraced calls and the peak
    from a separate one (``trace_memory``).
    """
    best, cpu, out = np.inf, 0.0, None
    for _ in range(max(1, repeats)):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        seconds = time.perf_counter() - t0
        if seconds < best:
            best, cpu = seconds, time.process_time() - c0
    peak = None
    if trace_memory:
        tracemalloc.start()
        try:
            fn()
            peak = tracemalloc.get_traced_memory()[1] / 2**20
        finally:
            tracemalloc.stop()
    return Timing(out, float(best), float(cpu), peak)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def load_average() -> float:
    """The 1-minute load average (how busy the machine was)."""
    return float(os.getloadavg()[0])


@dataclass
class BenchResult(RunResult):
    """The rows a benchmark measured, one dict per step.

    Every row has a ``step`` name; the other keys are the step's numbers (seconds, sizes, ratios).
    ``to_dict`` gives ``{"benchmark", "config", "rows"}``; the markdown report is one table of the
    rows' common columns per step kind.
    """

    benchmark: str
    title: str
    config: Any
    rows: list[dict[str, Any]] = field(default_factory=list)
    progress: bool = field(default=False, repr=False)

    def add(self, step: str, **values: Any) -> dict[str, Any]:
        """Append the row ``{"step": step, **values}`` (printed as JSON on stderr with progress)."""
        row = {"step": step, **values}
        self.rows.append(row)
        if self.progress:
            print(json.dumps(row, default=to_jsonable), file=sys.stderr, flush=True)
        return row

    def row(self, step: str) -> dict[str, Any]:
        """The first row of ``step``."""
        for r in self.rows:
            if r["step"] == step:
                return r
        raise KeyError(step)

    def to_dict(self) -> dict[str, Any]:
        return {"benchmark": self.benchmark, "config": asdict(self.config), "rows": self.rows}

    def to_markdown(self) -> str:
        lines = [f"# hioc bench {self.benchmark}", "", self.title, ""]
        for r in self.rows:
            keys = [k for k in r if k != "step"]
            lines += [
                f"## {r['step']}",
                "",
                markdown_table(["", "value"], [[k, r[k]] for k in keys]),
            ]
            lines.append("")
        return "\n".join(lines)
