"""MaxEnt IOC over many scenes, each with its own large graph, streamed from disk (paper 002, Eq. 4).

Paper 002 learns one cost function from demonstrations in many table-top scenes: every scene has
its own joint-space roadmap (Algorithm 1, M = 210,000 nodes, k = 15), its own node features and the
Eq. 3 projections of its demonstrations, and the weights maximise the likelihood of all the
projections at once (Eq. 4). One scene's graph and solver state take a few hundred MB, so holding 35
of them would take several GB. :class:`SceneGraph` keeps a scene on disk instead (a folder of
``.npy`` files, read into memory read-only when used) with only its sizes, its start and goal and its
demonstrated node paths in memory, and :func:`multi_scene_objective` visits the scenes one at a
time: load, solve, accumulate, release. Peak memory is one scene's working set, whatever the number
of scenes.

Features are the binary histogram features of :mod:`hioc.worlds.arm.features`, stored as one bin
index per group (``uint8`` (N, G)) and never expanded: the node cost is ``sum_g w[col_g(node)]``,
and expected feature counts are a ``bincount`` of the expected node visits over the active columns.
The objective is the mean NLL of :mod:`hioc.estimators.maxent` (cost of a path = sum of the costs
of the nodes it enters):

    NLL(w) = (1/n) sum_i [ w . f(path_i) - V_w(start_i) ] + (l2/2) ||P w||^2,
    grad   = (1/n) sum_i [ f(path_i) - E_w[f | start_i, goal_i] ] + l2 P w,

with ``P`` the diagonal 0/1 mask of the penalised weights (all of them unless ``unpenalized=``).
"""

from __future__ import annotations

import json
import shutil
import uuid
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from hioc._validation import InstanceOf, Interval
from hioc.errors import (
    ConvergenceError,
    DivergenceError,
    InvalidDemonstrationError,
    InvalidParameterError,
)
from hioc.estimators.base import Estimator, EstimatorCallback
from hioc.estimators.binned import binned_costs, binned_counts, head_costs, head_sums
from hioc.estimators.scene_cache import scene_cache
from hioc.graph import Graph
from hioc.optim import lbfgs
from hioc.planning import expected_edge_visits, soft_cost_to_go
from hioc.planning.layout import GoalLayout, goal_layout, remember_layout

__all__ = [
    "MultiSceneMaxEntIOC",
    "SceneGraph",
    "check_scenes",
    "multi_scene_objective",
    "scene_objective",
]

_FILES = ("indptr", "heads", "bins", "offsets")


@dataclass(frozen=True, eq=False)
class SceneGraph:
    """One scene's graph, features and demonstrated paths, kept in a folder on disk.

    Build one with :meth:`write`. Only the fields below live in memory; :meth:`load` reads the
    graph (its in-edge CSR memory-mapped) when a computation needs it.

    Attributes
    ----------
    folder : Path
        Holds ``indptr.npy`` (N + 1,) int64, ``heads.npy`` (E,) int32, ``bins.npy`` (N, G) uint8,
        ``offsets.npy`` (G + 1,) int64 (first column of every group), the in-edge CSR of the graph
        (``rev_indptr``, ``rev_edges``, ``rev_tails``: ``Graph.reverse``, cached so that a reload
        does not sort the edges again), the goal's sweep layout (``layout_*.npy``:
        :class:`hioc.planning.layout.GoalLayout`, cached so that a reload does not search and
        renumber the graph again) and ``meta.json``.
    n_nodes, n_edges, n_features : int
    start_node, goal_node : int
    paths : tuple of array of int
        Node paths of the demonstrations (each from ``start_node`` to ``goal_node``).
    name : str
        Scene label (the task scene's id).
    """

    folder: Path
    n_nodes: int
    n_edges: int
    n_features: int
    start_node: int
    goal_node: int
    paths: tuple[np.ndarray, ...]
    name: str = ""

    @classmethod
    def write(
        cls,
        folder: str | Path,
        graph: Graph,
        bins: np.ndarray,
        offsets: np.ndarray,
        start_node: int,
        goal_node: int,
        paths: Sequence[Any],
        name: str = "",
    ) -> SceneGraph:
        """Write a scene into ``folder`` (created; replaced if it exists) and return its handle.

        Parameters
        ----------
        graph : Graph
            The scene's graph (its own features are not stored).
        bins : array of uint8, shape (N, G)
            Active bin of every histogram group at every node (``ArmFeatures.bins``).
        offsets : array of int, shape (G + 1,)
            ``ArmFeatures.offsets``; ``offsets[-1]`` is the number of features D.
        paths : sequence of array of int
            Demonstrated node paths from ``start_node`` to ``goal_node`` (may be empty for a test
            scene).

        Raises
        ------
        InvalidDemonstrationError
            A path that is not a walk along the graph's edges from the start to the goal.
        InvalidParameterError
            Bins and offsets that do not fit the graph.
        """
        if not isinstance(graph, Graph):
            raise InvalidParameterError(
                f"SceneGraph.write needs a Graph; got {type(graph).__name__}."
            )
        bins = np.ascontiguousarray(bins, dtype=np.uint8)
        offsets = np.asarray(offsets, dtype=np.int64)
        n = graph.n_nodes
        if bins.ndim != 2 or bins.shape[0] != n or offsets.shape != (bins.shape[1] + 1,):
            raise InvalidParameterError(
                f"SceneGraph.write needs bins of shape ({n}, G) and offsets of shape (G + 1,); got "
                f"{bins.shape} and {offsets.shape}."
            )
        if bins.size and np.any(bins.astype(np.int64) + offsets[:-1] >= offsets[1:]):
            raise InvalidParameterError("SceneGraph.write: a bin index exceeds its group's size.")
        for node, label in ((start_node, "start_node"), (goal_node, "goal_node")):
            if not 0 <= int(node) < n:
                raise InvalidParameterError(
                    f"{label} must be a node id in [0, {n - 1}]; got {node}."
                )
        clean = []
        for i, p in enumerate(paths):
            p = np.asarray(p, dtype=np.int64)
            if p.ndim != 1 or p.size < 2 or p[0] != start_node or p[-1] != goal_node:
                raise InvalidDemonstrationError(
                    f"path {i} of scene {name!r} must run from node {start_node} to node "
                    f"{goal_node}; got {p[:1].tolist()} .. {p[-1:].tolist()} ({p.size} nodes)."
                )
            graph.edge_ids(p[:-1], p[1:])  # raises on a missing edge
            clean.append(p)
        folder = Path(folder)
        scene_cache.forget(folder)
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        np.save(folder / "indptr.npy", np.asarray(graph.indptr, dtype=np.int64))
        np.save(folder / "heads.npy", np.asarray(graph.heads, dtype=np.int32))
        np.save(folder / "bins.npy", bins)
        np.save(folder / "offsets.npy", offsets)
        _save_reverse(folder, graph)
        _save_layout(folder, graph, int(goal_node))
        if graph.positions is not None:
            np.save(folder / "positions.npy", np.asarray(graph.positions))
        meta = {"start_node": int(start_node), "goal_node": int(goal_node), "name": name,
                "paths": [p.tolist() for p in clean],
                "written": uuid.uuid4().hex}  # fmt: skip  # a new token: the scene cache's key
        (folder / "meta.json").write_text(json.dumps(meta))
        return cls(folder, n, graph.n_edges, int(offsets[-1]), int(start_node), int(goal_node),
                   tuple(clean), name)  # fmt: skip

    @classmethod
    def open(cls, folder: str | Path) -> SceneGraph:
        """The handle of a scene written earlier by :meth:`write`."""
        folder = Path(folder)
        try:
            meta = json.loads((folder / "meta.json").read_text())
            indptr = np.load(folder / "indptr.npy", mmap_mode="r")
            heads = np.load(folder / "heads.npy", mmap_mode="r")
            offsets = np.load(folder / "offsets.npy")
        except (OSError, ValueError) as exc:
            raise InvalidParameterError(
                f"{str(folder)!r} is not a scene folder written by SceneGraph.write ({exc})."
            ) from None
        paths = tuple(np.asarray(p, dtype=np.int64) for p in meta["paths"])
        return cls(folder, indptr.size - 1, heads.size, int(offsets[-1]), meta["start_node"],
                   meta["goal_node"], paths, meta.get("name", ""))  # fmt: skip

    @property
    def n_demos(self) -> int:
        """Number of demonstrated paths."""
        return len(self.paths)

    def load(self) -> tuple[Graph, np.ndarray]:
        """The graph (read-only, placeholder features) and the active columns (N, G) int64."""
        graph, bins, offsets = self.load_bins()
        return graph, bins.astype(np.int64) + offsets[:-1]

    def load_bins(self) -> tuple[Graph, np.ndarray, np.ndarray]:
        """The graph (read-only, placeholder features), the bins (N, G) uint8 (read-only)
        and the groups' first columns (G + 1,) int64: the column of group ``j`` at node ``i`` is
        ``offsets[j] + bins[i, j]`` (what :meth:`load` widens into a column matrix).

        Scenes small enough stay open between calls (:mod:`hioc.estimators.scene_cache`, a
        bounded cache keyed by the folder's current contents); the objects are read-only."""
        stamp = scene_cache.stamp(self.folder)
        kept = scene_cache.get(self.folder, stamp)
        if kept is not None:
            return kept
        indptr, heads, bins, offsets = (_read(self.folder / f"{name}.npy") for name in _FILES)
        graph = Graph(indptr, heads, node_features=np.ones((self.n_nodes, 1)))
        _load_reverse(self.folder, graph)
        _load_layout(self.folder, graph, self.goal_node)
        opened = (graph, bins, offsets)
        size = sum(f.stat().st_size for f in self.folder.glob("*.npy") if f.name != "positions.npy")
        scene_cache.put(self.folder, stamp, opened, size)
        return opened

    def edge_costs(self, w: np.ndarray) -> tuple[Graph, np.ndarray, np.ndarray]:
        """The graph, its node costs (N,) and edge costs (E,) under weights ``w`` (D,): an edge
        costs its head's node cost (the node features' cost of entering it), from the bins."""
        graph, bins, offsets = self.load_bins()
        node_cost = binned_costs(bins, offsets, np.asarray(w, dtype=np.float64))
        return graph, node_cost, head_costs(node_cost, graph.heads)[0]

    def cache_reverse(self) -> None:
        """Write the in-edge CSR and goal layout caches into a scene folder written before they
        existed (nothing to do for a folder that has them)."""
        has_reverse = all((self.folder / f"{name}.npy").exists() for name in _REVERSE)
        has_layout = all((self.folder / f"layout_{n}.npy").exists() for n in GoalLayout.ARRAYS)
        if not (has_reverse and has_layout):
            indptr = np.load(self.folder / "indptr.npy", mmap_mode="r")
            heads = np.load(self.folder / "heads.npy", mmap_mode="r")
            graph = Graph(indptr, heads, node_features=np.ones((self.n_nodes, 1)))
            if has_reverse:
                _load_reverse(self.folder, graph)
            else:
                _save_reverse(self.folder, graph)
            if not has_layout:
                _save_layout(self.folder, graph, self.goal_node)

    def positions(self) -> np.ndarray:
        """Node configurations (N, n), memory-mapped (the graph's positions when written)."""
        path = self.folder / "positions.npy"
        if not path.exists():
            raise InvalidParameterError(
                f"scene {self.name!r} was written without node positions; write it from a graph "
                "with positions (a Roadmap's graph)."
            )
        return np.load(path, mmap_mode="r")

    def demo_features(self, columns: np.ndarray) -> np.ndarray:
        """Summed feature counts (D,) of the demonstrated paths (every node entered after the start)."""
        out = np.zeros(self.n_features)
        for p in self.paths:
            out += np.bincount(columns[p[1:]].ravel(), minlength=self.n_features)
        return out


_REVERSE = ("rev_indptr", "rev_edges", "rev_tails")


def _read(path: Path) -> np.ndarray:
    """A scene array read whole into memory, read-only (so a Graph shares it without a copy).

    Read, not memory-mapped: the kernels of one gradient reach the layout's arrays in a
    scattered order, and on a file mapping every 4 KiB page costs a fault and a TLB entry of
    its own, where numpy's large allocations get 2 MiB pages. One 210,000-node scene's gradient
    (8 scenes, 3 rounds, page cache warm, one thread; 2026-12-22): 268-288 ms mapped, 249-256 ms
    read (the read included), 237 ms with the arrays already in memory."""
    out = np.load(path)
    out.flags.writeable = False
    return out


def _save_reverse(folder: Path, graph: Graph) -> None:
    """Cache the graph's in-edge CSR (``Graph.reverse``) on disk beside the graph.

    Every solve needs it (Dijkstra and the soft values run from the goal on the reversed graph),
    and computing it is a stable argsort of the E heads: half the time of one 210,000-node scene's
    gradient when the scene is reloaded from disk at every evaluation.
    """
    for name, arr in zip(_REVERSE, graph.reverse, strict=True):
        np.save(folder / f"{name}.npy", arr)


def _load_reverse(folder: Path, graph: Graph) -> None:
    """Hand the cached in-edge CSR (memory-mapped) to ``graph``, if the folder has it.

    ``Graph.reverse`` is a cached property, a pure function of ``heads``: filling its cache with
    the arrays computed from the same heads at write time gives the same values without the sort.
    """
    files = [folder / f"{name}.npy" for name in _REVERSE]
    if all(f.exists() for f in files):
        # Mapped, not read: the gradient's solves run on the goal layout and need no in-edge CSR
        # (only fallbacks do), so its pages are read only if one of those runs.
        arrays = tuple(np.load(f, mmap_mode="r") for f in files)
        if arrays[0].shape == (graph.n_nodes + 1,) and arrays[1].shape == (graph.n_edges,):
            graph.__dict__["reverse"] = arrays


def _save_layout(folder: Path, graph: Graph, goal: int) -> None:
    """Cache the goal's sweep layout (:class:`GoalLayout`, transpose included) beside the graph.

    The soft solves build it from the graph's structure and the goal alone, once per ``Graph``
    object; a streamed scene is a new ``Graph`` at every evaluation, so without this file every
    evaluation would search and renumber the 210,000-node graph again (0.2-0.3 CPU s a scene).
    """
    for name, arr in goal_layout(graph, goal).arrays().items():
        np.save(folder / f"layout_{name}.npy", arr)


def _load_layout(folder: Path, graph: Graph, goal: int) -> None:
    """Hand the cached goal layout (memory-mapped) to the solver's cache for ``graph``, if the
    folder has it (scene folders written before the cache existed build it on first use)."""
    files = {name: folder / f"layout_{name}.npy" for name in GoalLayout.ARRAYS}
    if all(f.exists() for f in files.values()):
        arrays = {name: _read(f) for name, f in files.items()}
        remember_layout(graph, GoalLayout.from_arrays(graph, goal, arrays))


def scene_objective(
    w: np.ndarray, scene: SceneGraph, *, horizon: int | None = None, tol: float = 1e-10
) -> tuple[float, np.ndarray, np.ndarray]:
    """Summed NLL, summed gradient and per-path log-likelihoods of one scene's demonstrations.

    Returns ``(nll_sum, grad_sum (D,), log_likelihoods (n_demos,))``; ``nll_sum`` is ``inf`` (the
    gradient NaN) where ``w`` leaves the model's domain (a negative cost, an infinite partition
    function).
    """
    graph, bins, offsets = scene.load_bins()
    node_cost = binned_costs(bins, offsets, w)
    costs, low = head_costs(node_cost, graph.heads)
    costs.flags.writeable = False  # the solves check it once (soft_cost_to_go), not again
    bad = (np.inf, np.full_like(w, np.nan), np.full(scene.n_demos, -np.inf))
    if low < 0:
        return bad
    try:
        soft = soft_cost_to_go(graph, costs, scene.goal_node, horizon, tol=tol)
        starts = np.zeros(scene.n_nodes)
        starts[scene.start_node] = scene.n_demos
        visits = expected_edge_visits(
            graph, costs, starts, scene.goal_node, horizon, values=soft, tol=tol
        )
    except (DivergenceError, ConvergenceError):
        return bad
    node_visits = head_sums(graph.heads, visits, scene.n_nodes)
    expected = binned_counts(bins, offsets, node_visits, scene.n_features)
    demo = np.zeros(scene.n_features)
    for p in scene.paths:
        entered = np.ascontiguousarray(bins[p[1:]])
        entered.flags.writeable = (
            False  # the argument types of ``bins`` (a read-only map): one build
        )
        demo += binned_counts(entered, offsets, np.ones(entered.shape[0]), scene.n_features)
    v_start = float(soft.values[scene.start_node])
    path_costs = np.array([node_cost[p[1:]].sum() for p in scene.paths])
    loglik = v_start - path_costs
    return float(-loglik.sum()), demo - expected, loglik


def multi_scene_objective(
    w: Any,
    scenes: Sequence[SceneGraph],
    *,
    l2: float = 0.0,
    horizon: int | None = None,
    tol: float = 1e-10,
    penalized: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """Mean NLL over every demonstration of every scene and its gradient (Eq. 4), one scene at a time.

    ``penalized`` (bool (D,), default all) says which weights the ``l2`` term acts on. Returns
    ``(nll, grad (D,))``; ``inf`` and NaN outside the model's domain.
    """
    w = np.asarray(w, dtype=np.float64)
    wp = w if penalized is None else np.where(penalized, w, 0.0)
    scenes = check_scenes(scenes, "multi_scene_objective")
    n = sum(s.n_demos for s in scenes)
    nll, grad = 0.0, np.zeros_like(w)
    for scene in scenes:
        part, g, _ = scene_objective(w, scene, horizon=horizon, tol=tol)
        if not np.isfinite(part):
            return np.inf, np.full_like(w, np.nan)
        nll += part
        grad += g
    return nll / n + 0.5 * l2 * float(wp @ wp), grad / n + l2 * wp


def check_scenes(scenes: Any, owner: str, *, need_demos: bool = True) -> list[SceneGraph]:
    if isinstance(scenes, SceneGraph):
        scenes = [scenes]
    scenes = list(scenes) if scenes is not None else []
    for i, s in enumerate(scenes):
        if not isinstance(s, SceneGraph):
            raise InvalidDemonstrationError(
                f"scene {i} given to {owner} is a {type(s).__name__}, not a SceneGraph; build "
                "scenes with hioc.worlds.arm.learning.scene_graph(...)."
            )
    if need_demos and sum(s.n_demos for s in scenes) == 0:
        raise InvalidDemonstrationError(
            f"{owner} needs at least one demonstrated path; got {len(scenes)} scenes holding none. "
            "Pass the training scenes with their demonstrations."
        )
    if scenes:
        d0 = scenes[0].n_features
        for i, s in enumerate(scenes):
            if s.n_features != d0:
                raise InvalidDemonstrationError(
                    f"scene {i} ({s.name!r}) has {s.n_features} features but scene 0 has {d0}; "
                    "every scene must use the same feature groups."
                )
    return scenes


class MultiSceneMaxEntIOC(Estimator):
    """MaxEnt IOC (paper 002, Eq. 4) over many scenes, each with its own graph, streamed from disk.

    Parameters
    ----------
    l2 : float, default 0.0
        L2 regularisation strength.
    unpenalized : None or array-like of int, default None
        Features the L2 term leaves alone. ``unpenalized=[D - 1]`` with the constant feature last
        shrinks the model towards the constant-feature model instead of towards zero cost: every
        node has exactly one active bin per histogram group, so the level of the node cost (which
        sets the length of the likely paths) can sit in the free constant weight, and as ``l2``
        grows the fit tends to the constant-feature model's maximum-likelihood fit.
    horizon : int or None, default None
        Path-length bound (finite-horizon MaxEnt), or None for all paths.
    init : None, float or array of shape (D,), default None
        Starting weights; None draws them uniformly from ``[0.5, 1.5]`` with ``random_state``
        (the paper initialises randomly), doubled until the partition function is finite.
    active : None or array-like of int, default None
        Indices of the features that are fitted; the others stay at 0 (``active=[D - 1]`` with the
        constant feature last gives the constant-feature baseline). None fits all.
    random_state : int, default 0
        Seed of the random initial weights.
    max_iter : int, default 100
    tol : float, default 1e-6
        Relative tolerance on the loss (L-BFGS-B).
    progress : bool, default True
    executor : concurrent.futures.Executor or None, default None
        Evaluate the scenes' terms on this executor: each worker gets a few scene handles (folder
        path and demonstrated paths) once and loads the scenes from disk itself (the folders must
        be readable at the same path there); the terms are summed in a fixed order, and the fit
        equals the serial one to ~1e-10 (see :mod:`hioc.estimators.parallel_terms`). Not saved in
        model files: pass it again to ``load``.

    Attributes
    ----------
    weights_ : array, shape (D,)
    loss_, history_, n_iter_, converged_, n_features_in_
        As every hioc estimator (see :mod:`hioc.estimators.base`).
    """

    _kind = "hioc.MultiSceneMaxEntIOC"
    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {
        "l2": [Interval(float, 0.0, None, closed="left")],
        "horizon": [Interval(int, 1, None, closed="left"), None],
        "init": [None, Interval(float, 0.0, None, closed="left"), "array-like"],
        "active": [None, "array-like"],
        "unpenalized": [None, "array-like"],
        "random_state": [Interval(int, 0, None, closed="left")],
        "max_iter": [Interval(int, 1, None, closed="left")],
        "tol": [Interval(float, 0.0, None)],
        "progress": [InstanceOf(bool)],
        "executor": [None, InstanceOf(Executor)],
    }

    def __init__(
        self,
        *,
        l2: float = 0.0,
        horizon: int | None = None,
        init: Any = None,
        active: Any = None,
        unpenalized: Any = None,
        random_state: int = 0,
        max_iter: int = 100,
        tol: float = 1e-6,
        progress: bool = True,
        executor: Executor | None = None,
    ) -> None:
        self.l2 = l2
        self.horizon = horizon
        self.init = init
        self.active = active
        self.unpenalized = unpenalized
        self.random_state = random_state
        self.max_iter = max_iter
        self.tol = tol
        self.progress = progress
        self.executor = executor

    def _mask(self, d: int, name: str = "active") -> np.ndarray:
        value = getattr(self, name)
        mask = np.ones(d, dtype=bool)
        if value is not None:
            idx = np.asarray(value)
            if (
                idx.ndim != 1
                or not np.issubdtype(idx.dtype, np.integer)
                or (idx.size and (idx.min() < 0 or idx.max() >= d))
            ):
                raise InvalidParameterError(
                    f"The {name!r} parameter of MultiSceneMaxEntIOC must be feature indices in "
                    f"[0, {d - 1}]. Got {value!r} instead."
                )
            mask[:] = False
            mask[idx] = True
        return mask

    def fit(
        self, scenes: Sequence[SceneGraph], *, callback: EstimatorCallback | None = None
    ) -> MultiSceneMaxEntIOC:
        """Fit the weights to the demonstrated paths of every training scene (Eq. 4)."""
        self._validate_params()
        scenes = check_scenes(scenes, type(self).__name__)
        d = scenes[0].n_features
        mask = self._mask(d)
        penalized = ~self._mask(d, "unpenalized") if self.unpenalized is not None else None
        if self.init is None:
            w0 = np.random.default_rng(self.random_state).uniform(0.5, 1.5, d)
        elif isinstance(self.init, (int, float, np.number)):
            w0 = np.full(d, float(self.init))
        else:
            w0 = np.asarray(self.init, dtype=np.float64)
        if w0.shape != (d,) or not np.all(np.isfinite(w0)) or np.any(w0 < 0):
            raise InvalidParameterError(
                f"The 'init' parameter of MultiSceneMaxEntIOC must be a finite non-negative array "
                f"of shape ({d},). Got shape {w0.shape} instead."
            )
        w0 = np.where(mask, w0, 0.0)

        def fun(w: np.ndarray) -> tuple[float, np.ndarray]:
            return multi_scene_objective(
                w, scenes, l2=self.l2, horizon=self.horizon, penalized=penalized
            )

        if self.executor is not None:
            from hioc.estimators.parallel_terms import scene_terms

            terms = scene_terms(self.executor, scenes, self.horizon)
            n = sum(s.n_demos for s in scenes)

            def fun(w: np.ndarray) -> tuple[float, np.ndarray]:
                nll, grad = terms(w)
                wp = w if penalized is None else np.where(penalized, w, 0.0)
                return nll / n + 0.5 * self.l2 * float(wp @ wp), grad / n + self.l2 * wp

        for _ in range(30):  # cheap costs may make Z infinite: scale up until finite
            if np.isfinite(fun(w0)[0]):
                break
            w0 = 2.0 * w0
        else:
            raise DivergenceError(
                "the MaxEnt partition function diverges at the starting weights: pass larger "
                "init=... or horizon=T."
            )
        bounds = [(0.0, None) if m else (0.0, 0.0) for m in mask]
        res = lbfgs(
            fun, w0, bounds=bounds, max_iter=self.max_iter, tol=self.tol, progress=self.progress,
            desc="MultiSceneMaxEntIOC", callback=self._optimizer_callback(callback, "fit"),
        )  # fmt: skip
        self._finish_fit({"fit": res}, final=res)
        return self

    def log_likelihood(self, scenes: Sequence[SceneGraph]) -> np.ndarray:
        """Log-probability of every demonstrated path of every scene, in order, shape (n,)."""
        w = self._check_fitted()
        scenes = check_scenes(scenes, "log_likelihood")
        if scenes[0].n_features != w.size:
            raise InvalidParameterError(
                f"the scenes have {scenes[0].n_features} features; this model was fitted on {w.size}."
            )
        out = [scene_objective(w, s, horizon=self.horizon)[2] for s in scenes if s.n_demos]
        loglik = np.concatenate(out)
        if not np.all(np.isfinite(loglik)):
            raise DivergenceError(
                "the partition function of some scene diverges under these weights (or a cost is "
                "negative); the model gives no finite likelihood there. Refit with horizon=T."
            )
        return loglik
