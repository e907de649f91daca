"""One MaxEnt gradient over 35 arm scenes of 210,000 nodes (paper 002, Eq. 4), against 35 single-scene gradients.

Rows:

* ``build``: per training scene, the roadmap (Algorithm 1), the ~100 histogram features of its
  nodes and the write to disk (:func:`hioc.worlds.arm.learning.scene_graph`), seconds summed over
  the scenes, with the bytes on disk: what the full run of ``hioc reproduce manipulation`` pays
  once per scene;
* ``single_scene``: the baseline, each scene's graph held in memory with its one-hot feature matrix
  (scipy CSR) and MaxEntIOC's objective (:func:`hioc.estimators.maxent.maxent_objective`) timed on
  it alone, warm (after one untimed call, so the graph's cached in-edge arrays are there, as in
  every step of a fit after the first); the row reports the sum over the scenes (wall and CPU
  seconds) of the best of ``repeats`` whole passes (every pass times each scene once: the same
  estimator as the streamed row's best call), the largest one and the tracemalloc peak of one
  scene's gradient;
* ``multi_scene``: one :func:`hioc.estimators.manipulation.multi_scene_objective` call over all the
  scenes, streamed from disk one at a time (scenes that fit the bounded cache of opened scenes,
  :mod:`hioc.estimators.scene_cache`, stay open between calls: at M = 2,000 all of them, at the
  paper's M = 210,000, about 150 MB a scene, none); its time against the sum of the single-scene ones
  (``ratio`` <= 1 is the claim, best against best; ``cpu_ratio`` the same in CPU seconds, less
  sensitive to a shared machine's load; each baseline pass is followed by one streamed call, and
  ``paired_ratios`` / ``median_paired_ratio`` compare the two of each pair, which saw the same
  drift of the host's speed), its tracemalloc peak in scenes' worth, and the largest difference
  between its gradient and the demonstration-weighted mean of the single-scene gradients.

Each scene is a random ``laptop`` scene of :func:`hioc.worlds.arm.learning_scenes.make_learning_scene`;
its "demonstration" is the least-cost path under unit weights (the gradient's cost does not depend on
which path is demonstrated, and Eq. 3's projection is timed in ``hioc bench roadmap``). Weights are
uniform in [0.5, 1.5], as the fit's random start.

    hioc bench manipulation --folder DIR    # 35 scenes x M = 210,000, k = 15, kept in DIR
    hioc bench manipulation --quick         # 3 scenes x M = 2,000

Scenes are cached in ``--folder``: a rerun (after an interruption, say) opens the scenes already
built for the same size and seed and builds only the missing ones.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hioc._validation import check_param
from hioc.bench.common import BenchResult, load_average, peak_rss_mb, timed
from hioc.data import Demonstration
from hioc.errors import HiocError
from hioc.estimators.manipulation import SceneGraph, multi_scene_objective
from hioc.estimators.maxent import maxent_objective
from hioc.planning import most_likely_path
from hioc.roadmap import sample_roadmap
from hioc.worlds.arm.features import DEFAULT_GROUPS, ArmFeatures
from hioc.worlds.arm.learning_scenes import make_learning_scene

__all__ = ["Config", "run"]


@dataclass(frozen=True)
class Config:
    """Size of the multi-scene gradient benchmark.

    Attributes
    ----------
    n_scenes : int
        Training scenes (paper 002: about 35 a task, 70 % of 50).
    n_nodes : int
        Roadmap nodes M of every scene (paper 002: 210,000).
    k : int
        Nearest neighbours (paper 002: 15).
    repeats : int
        Timed passes of each row (the best pass kept: for the baseline a pass times every
        scene's gradient once).
    folder : str
        Where the scenes are written ("" for a temporary folder, removed afterwards).
    reuse : bool
        Open the scenes already in ``folder`` (from an earlier run of the same size) instead of
        building them; if there are fewer than ``n_scenes``, they are cycled (``distinct_scenes``
        in the ``build`` row says how many differ; the build times are then zero).
    seed : int
    """

    n_scenes: int = 35
    n_nodes: int = 210_000
    k: int = 15
    repeats: int = 1
    folder: str = ""
    reuse: bool = False
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """3 scenes of 2,000 nodes (a few seconds)."""
        return cls(n_scenes=3, n_nodes=2_000, k=8)

    def __post_init__(self) -> None:
        owner = "manipulation.Config"
        for name in ("n_scenes", "n_nodes", "k", "repeats"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")


def _disk_mb(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 2**20


def _warm_up(root: Path, w: np.ndarray) -> None:
    """Both objectives once on a 300-node scene, so no timing includes loading numba kernels."""
    ts = make_learning_scene("laptop", seed=0)
    rm = sample_roadmap(ts.start, ts.goal, ts.arm.lower, ts.arm.upper, n_nodes=300, k=6,
                        rng=np.random.default_rng(0), progress=False)  # fmt: skip
    feats = ts.features(rm.positions)
    path = most_likely_path(rm.graph, feats.costs(w)[rm.graph.heads], 0, rm.goal_node)
    scene = SceneGraph.write(root / "warm-up", rm.graph, feats.bins, feats.offsets, 0,
                             rm.goal_node, [path])  # fmt: skip
    multi_scene_objective(w, [scene])
    demo = Demonstration(rm.graph.with_features(node_features=feats.to_csr()), path)
    maxent_objective(w, [demo])
    shutil.rmtree(scene.folder, ignore_errors=True)


def _scene(
    config: Config, root: Path, i: int
) -> tuple[SceneGraph, tuple[float, float, float] | None]:
    """Scene ``i`` of the benchmark: opened from ``root`` when an earlier run built it (its key file
    matches this size and seed), else built and written (with the seconds of its three steps).

    Each scene has its own seeds (scene ``seed * 1000 + i``, roadmap ``[seed, i]``), so a scene
    built by an interrupted run is the one a complete run would build: the build resumes.
    """
    folder = root / f"scene{i:03d}"
    key = {"n_nodes": config.n_nodes, "k": config.k, "seed": config.seed, "index": i,
           "version": 2}  # fmt: skip
    key_file = folder / "bench_key.json"
    if key_file.exists() and json.loads(key_file.read_text()) == key:
        scene = SceneGraph.open(folder)
        scene.cache_reverse()  # scenes built before the in-edge cache existed
        return scene, None
    ts = make_learning_scene("laptop", seed=config.seed * 1000 + i)
    t0 = time.perf_counter()
    rm = sample_roadmap(ts.start, ts.goal, ts.arm.lower, ts.arm.upper, n_nodes=config.n_nodes,
                        k=config.k, rng=np.random.default_rng([config.seed, i]), progress=False)  # fmt: skip
    t1 = time.perf_counter()
    feats = ts.features(rm.positions)
    t2 = time.perf_counter()
    unit = np.ones(feats.n_features)
    path = most_likely_path(rm.graph, feats.costs(unit)[rm.graph.heads], 0, rm.goal_node)
    scene = SceneGraph.write(folder, rm.graph, feats.bins, feats.offsets, rm.start_node,
                             rm.goal_node, [path], f"laptop-{i}")  # fmt: skip
    key_file.write_text(json.dumps(key))
    return scene, (t1 - t0, t2 - t1, time.perf_counter() - t2)


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Build the scenes, time the single-scene gradients, then one gradient over all of them."""
    result = BenchResult(
        "manipulation",
        f"MaxEnt gradient over {config.n_scenes} laptop scenes of M = {config.n_nodes} nodes, "
        f"k = {config.k}; {os.cpu_count()} CPUs.",
        config,
        progress=progress,
    )
    common = {"n_scenes": config.n_scenes, "n_nodes": config.n_nodes, "k": config.k}
    own = not config.folder
    root = Path(tempfile.mkdtemp(prefix="hioc-bench-manip-")) if own else Path(config.folder)
    try:
        scenes: list[SceneGraph] = []
        t_roadmap = t_features = t_write = 0.0
        if config.reuse:
            found = sorted(p for p in root.glob("scene*") if (p / "meta.json").exists())
            distinct = [SceneGraph.open(p) for p in found[: config.n_scenes]]
            for scene in distinct:
                scene.cache_reverse()  # scenes built before the in-edge cache existed
            if not distinct or any(s.n_nodes != config.n_nodes for s in distinct):
                raise HiocError(
                    f"--reuse found {len(distinct)} scenes, or scenes of another size than "
                    f"n_nodes={config.n_nodes}, in {str(root)!r}; build them first (without "
                    "--reuse)."
                )
            # Fewer on disk than asked for: cycle through them (each is streamed from disk anew).
            scenes = [distinct[i % len(distinct)] for i in range(config.n_scenes)]
        built = cached = 0
        for i in range(0 if config.reuse else config.n_scenes):
            scene, times = _scene(config, root, i)
            scenes.append(scene)
            if times is None:
                cached += 1
                continue
            built += 1
            t_roadmap, t_features, t_write = (
                t_roadmap + times[0],
                t_features + times[1],
                t_write + times[2],
            )
        result.add(
            "build", **common, reused=config.reuse,
            distinct_scenes=len({str(s.folder) for s in scenes}),
            mean_edges=np.mean([s.n_edges for s in scenes]), roadmap_s=t_roadmap,
            features_s=t_features, path_and_write_s=t_write,
            built_now=built, cached=cached,
            per_scene_s=(t_roadmap + t_features + t_write) / max(built, 1),
            disk_mb=_disk_mb(root), load_avg_1min=load_average(), peak_rss_mb=peak_rss_mb(),
        )  # fmt: skip

        w = np.random.default_rng(config.seed + 1).uniform(0.5, 1.5, scenes[0].n_features)
        _warm_up(root, w)  # compiled kernels loaded before anything is timed
        # Whole passes over the scenes, the best pass kept: the same estimator as the streamed
        # row's (the best of ``repeats`` whole calls). Keeping each scene's best call instead
        # sums 35 minima against the minimum of sums, and favours the baseline by the noise.
        # Each baseline pass is followed by one streamed call (paired: a shared host's speed
        # drifts over the minutes a run takes, and both members of a pair see the same drift).
        passes, streamed, grads, nlls, peak_one = [], [], [], [], 0.0
        for r in range(config.repeats):
            single_s, single_cpu = [], []
            for i, s in enumerate(scenes):
                graph, _ = s.load()
                onehot = ArmFeatures(np.load(s.folder / "bins.npy"), DEFAULT_GROUPS).to_csr()
                demo = Demonstration(graph.with_features(node_features=onehot), s.paths[0])
                maxent_objective(
                    w, [demo]
                )  # warm: the graph's caches filled, as in a fit's later steps
                t = timed(lambda demo=demo: maxent_objective(w, [demo]),
                          trace_memory=r == 0 and i == 0)  # fmt: skip
                if r == 0:
                    peak_one = t.peak_mb if i == 0 else peak_one
                    nlls.append(t.result[0])
                    grads.append(t.result[1])
                single_s.append(t.seconds)
                single_cpu.append(t.cpu_seconds)
                del graph, onehot, demo, t
            passes.append((float(np.sum(single_s)), float(np.sum(single_cpu)), single_s))
            t = timed(lambda: multi_scene_objective(w, scenes))
            streamed.append((t.seconds, t.cpu_seconds, t.result))
        single_total, single_cpu_total, single_s = min(passes, key=lambda p: p[0])
        paired = [m[0] / b[0] for m, b in zip(streamed, passes, strict=True)]
        paired_cpu = [m[1] / b[1] for m, b in zip(streamed, passes, strict=True)]
        result.add(
            "single_scene", **common, baseline="MaxEntIOC objective, one in-memory scene at a time",
            total_s=single_total, cpu_total_s=single_cpu_total,
            max_s=float(np.max(single_s)), mean_s=single_total / len(scenes),
            pass_totals_s=[p[0] for p in passes],
            peak_traced_mb_one_scene=peak_one, load_avg_1min=load_average(),
        )  # fmt: skip

        seconds, cpu_seconds, (nll, grad) = min(streamed, key=lambda m: m[0])
        traced = timed(lambda: multi_scene_objective(w, scenes), trace_memory=True)
        ref_grad = np.mean(grads, axis=0)
        ref_nll = float(np.mean(nlls))
        if not np.isfinite(nll) or abs(nll - ref_nll) > 1e-8 * max(1.0, abs(ref_nll)):
            raise HiocError(
                f"the multi-scene NLL {nll} differs from the mean of the single-scene NLLs "
                f"{ref_nll}; the benchmark is invalid: report it with its seed."
            )
        result.add(
            "multi_scene", **common, seconds=seconds, cpu_seconds=cpu_seconds,
            single_scene_total_s=single_total, ratio=seconds / single_total,
            cpu_ratio=cpu_seconds / max(single_cpu_total, 1e-12),
            paired_ratios=paired, median_paired_ratio=float(np.median(paired)),
            median_paired_cpu_ratio=float(np.median(paired_cpu)),
            peak_traced_mb=traced.peak_mb, peak_in_scenes=traced.peak_mb / peak_one,
            max_grad_difference=float(np.max(np.abs(grad - ref_grad))),
            load_avg_1min=load_average(), peak_rss_mb=peak_rss_mb(),
        )  # fmt: skip
    finally:
        if own:
            shutil.rmtree(root, ignore_errors=True)
    return result
