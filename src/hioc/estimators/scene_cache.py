"""A bounded cache of opened scene folders, so that small scenes are not reopened at every evaluation.

A multi-scene fit evaluates every training scene at every L-BFGS step. Reopening a scene folder
(:meth:`hioc.estimators.manipulation.SceneGraph.load_bins`: 14 memory maps, the ``Graph`` checks,
the goal layout) costs a few milliseconds whatever the scene's size: on 2,000-node scenes, whose
gradient takes ~2 ms, that was most of a fit's time (1.5 of 2.1 s of scene terms in
``hioc reproduce manipulation --quick``). So opened scenes are kept, least recently used first out,
while their files total at most :attr:`SceneCache.budget` bytes (256 MiB by default): all the
scenes of a fit at M = 2,000 or 20,000, none at the paper's M = 210,000 (about 150 MB a scene),
where every evaluation streams each scene from disk as before. Memory stays bounded by the
budget, not by the number of scenes. A fit visits its scenes in the same order at every
evaluation, so when they do not all fit, least-recently-used eviction drops each scene just before
its turn comes again and nothing is gained (at M = 20,000, about 10 MB a scene, 35 scenes do not
fit the default budget): raise ``scene_cache.budget`` where memory allows, or set the environment
variable ``HIOC_SCENE_CACHE_MB`` (read when this module is imported: the default budget of every
process started with it, Dask and pool workers included). At the paper's size a worker keeping
its share of 35 scenes needs ~150 MB a scene; on 8 such scenes an evaluation took 1.64 s kept
against 1.87 s streamed (one thread; docs/manipulation_table1.md, the full run).

An entry is keyed by the folder and the identity of its ``meta.json`` (inode, modification time
and a hash of its bytes, which hold a token drawn at every write):
:meth:`~hioc.estimators.manipulation.SceneGraph.write` replaces a folder whole, writes
``meta.json`` last and drops the folder's entry, so a rewritten folder is opened afresh, in this
process or any other (a reused inode and a coarse clock cannot hide a new token). The
cached objects are read-only (a ``Graph`` never changes; the bins are a read-only map), so callers
share them. ``scene_cache.budget = 0`` turns the cache off; ``scene_cache.clear()`` empties it.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

__all__ = ["ENV_BUDGET", "SceneCache", "default_budget", "scene_cache"]


ENV_BUDGET = "HIOC_SCENE_CACHE_MB"
"""Environment variable: the default budget of :data:`scene_cache`, in MiB (256 without it)."""


def default_budget() -> int:
    """The default budget in bytes: ``HIOC_SCENE_CACHE_MB`` MiB when set, else 256 MiB.

    Raises
    ------
    InvalidParameterError
        The variable is set to something other than a non-negative whole number.
    """
    text = os.environ.get(ENV_BUDGET, "").strip()
    if not text:
        return 256 * 2**20
    if not text.isdigit():
        from hioc.errors import InvalidParameterError

        raise InvalidParameterError(
            f"{ENV_BUDGET} must be a whole number of MiB >= 0 (0 turns the scene cache off); got "
            f"{text!r}. Unset it for the default 256."
        )
    return int(text) * 2**20


class SceneCache:
    """Opened scenes by folder, least recently used evicted first, at most ``budget`` bytes of files."""

    def __init__(self, budget: int | None = None) -> None:
        self.budget = default_budget() if budget is None else budget
        self._entries: OrderedDict[str, tuple[tuple[int, int, int], Any, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    @staticmethod
    def stamp(folder: Path) -> tuple[int, int, int]:
        """The identity of a folder's current contents: its ``meta.json``'s inode, mtime and bytes."""
        path = folder / "meta.json"
        st = os.stat(path)
        return st.st_ino, st.st_mtime_ns, hash(path.read_bytes())

    def get(self, folder: Path, stamp: tuple[int, int, int]) -> Any:
        """The value kept for ``folder`` at ``stamp``, or None (and a stale entry dropped)."""
        key = str(folder)
        with self._lock:
            entry = self._entries.get(key)
            if entry is None:
                return None
            if entry[0] != stamp:
                self._drop(key)
                return None
            self._entries.move_to_end(key)
            return entry[1]

    def put(self, folder: Path, stamp: tuple[int, int, int], value: Any, nbytes: int) -> None:
        """Keep ``value`` for ``folder`` if ``nbytes`` fits the budget, evicting the oldest."""
        key = str(folder)
        with self._lock:
            if key in self._entries:
                self._drop(key)
            if nbytes > self.budget:
                return
            while self._entries and self._bytes + nbytes > self.budget:
                self._drop(next(iter(self._entries)))
            self._entries[key] = (stamp, value, nbytes)
            self._bytes += nbytes

    def forget(self, folder: Path) -> None:
        """Drop ``folder``'s entry (its contents are about to be replaced)."""
        with self._lock:
            if str(folder) in self._entries:
                self._drop(str(folder))

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()
            self._bytes = 0

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def nbytes(self) -> int:
        """Bytes of files behind the kept scenes."""
        return self._bytes

    def _drop(self, key: str) -> None:
        self._bytes -= self._entries.pop(key)[2]


scene_cache = SceneCache()
"""The process's cache of opened scenes (each Dask or pool worker has its own)."""
