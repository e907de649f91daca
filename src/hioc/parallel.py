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
chunks are forgotten when newer fits push them out). Over a fit, a process may end up holding
every chunk (an executor does not say which worker runs which task), i.e. the whole dataset.
"""

from __future__ import annotations

import uuid
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Any

__all__ = ["CACHE_FITS", "ChunkedTask", "split_contiguous"]

CACHE_FITS = 4
"""How many fits' chunks a worker process keeps."""

_MISSING = "hioc.parallel: chunk missing"
_CACHE: OrderedDict[str, dict[int, Any]] = OrderedDict()  # token -> {chunk index: chunk}


def _run(
    token: str, index: int, chunk: Any, task: Callable[..., Any], args: tuple[Any, ...]
) -> Any:
    """Worker side: ``task(chunk, *args)``, with ``chunk`` from the cache when not shipped."""
    if chunk is None:
        chunks = _CACHE.get(token)
        if chunks is None or index not in chunks:
            return _MISSING
        chunk = chunks[index]
        _CACHE.move_to_end(token)
    else:
        _CACHE.setdefault(token, {})[index] = chunk
        _CACHE.move_to_end(token)
        while len(_CACHE) > CACHE_FITS:
            _CACHE.popitem(last=False)
    return task(chunk, *args)


class ChunkedTask:
    """``task(chunk, *args)`` over fixed chunks on ``executor``, each chunk shipped once per worker.

    Parameters
    ----------
    executor : concurrent.futures.Executor
    task : callable ``(chunk, *args) -> result``
        A module-level function (it is pickled by reference for process pools).
    chunks : sequence
        The chunks (picklable); shipped with the first evaluation and to workers that lack them.
    """

    def __init__(self, executor: Executor, task: Callable[..., Any], chunks: Sequence[Any]) -> None:
        self.executor = executor
        self.task = task
        self.chunks = list(chunks)
        self.token = uuid.uuid4().hex
        self._shipped = False
        self.n_shipped = 0  # chunks sent so far (first evaluation + misses)

    def map(self, *args: Any) -> list[Any]:
        """``[task(chunk, *args) for chunk in chunks]``, evaluated on the executor, in chunk order."""
        ship = not self._shipped
        futures = [
            self.executor.submit(_run, self.token, i, c if ship else None, self.task, args)
            for i, c in enumerate(self.chunks)
        ]
        self.n_shipped += len(self.chunks) if ship else 0
        self._shipped = True
        results = [f.result() for f in futures]
        missing = [i for i, r in enumerate(results) if isinstance(r, str) and r == _MISSING]
        retries = {
            i: self.executor.submit(_run, self.token, i, self.chunks[i], self.task, args)
            for i in missing
        }
        self.n_shipped += len(missing)
        for i, f in retries.items():
            results[i] = f.result()
        return results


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
