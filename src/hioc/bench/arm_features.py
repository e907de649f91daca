"""All arm features for a 210,000-configuration graph (paper 002's M), per arm, against the numpy backend.

Configurations are drawn the way the roadmap of paper 002 (Algorithm 1) places its nodes: Gaussians
around the 21 waypoints of the straight line from start to goal, clipped to the joint limits, in a
random laptop scene. For each arm one row gives the problem size, the time of
:meth:`hioc.worlds.arm.tasks.TaskScene.features` (compiled kernel, after a warm-up call that
compiles it), the peak traced memory during the call (tracemalloc, which sees numpy's buffers), the
size of the compact features and of their CSR one-hot expansion, and the ratio against the
plain-numpy backend measured in the same run on a ``baseline_configurations`` subset (per
configuration). The two backends must give identical bins, or the benchmark raises.

    hioc bench arm-features                 # 210,000 configurations, WAM and Panda
    hioc bench arm-features --quick         # 2,000 configurations, WAM
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import psutil

from hioc._validation import check_param
from hioc.bench.common import BenchResult, timed
from hioc.errors import HiocError, InvalidParameterError
from hioc.worlds.arm.robots import ARMS
from hioc.worlds.arm.tasks import TaskScene, make_task_scene

__all__ = ["Config", "roadmap_like_configurations", "run"]


@dataclass(frozen=True)
class Config:
    """Sizes of the arm-feature benchmark.

    Attributes
    ----------
    n_configurations : int
        Configurations to featurise (paper 002: M = 210,000).
    baseline_configurations : int
        How many of them the numpy backend featurises (per-configuration ratio).
    arms : str
        Comma-separated arm names (``wam``, ``panda``).
    chunk_size : int
        Configurations per chunk of the kernel.
    seed : int
    """

    n_configurations: int = 210_000
    baseline_configurations: int = 21_000
    arms: str = "wam,panda"
    chunk_size: int = 4096
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        """2,000 configurations of the WAM (a second or two once the kernel is compiled)."""
        return cls(n_configurations=2_000, baseline_configurations=500, arms="wam")

    def __post_init__(self) -> None:
        owner = "arm_features.Config"
        for name in ("n_configurations", "baseline_configurations", "chunk_size"):
            check_param(owner, name, getattr(self, name), int, 1, None, closed="left")
        check_param(owner, "seed", self.seed, int, 0, None, closed="left")
        for arm in self.arm_names:
            if arm not in ARMS:
                raise InvalidParameterError(
                    f"The 'arms' parameter of {owner} must list arms of {sorted(ARMS)} separated "
                    f"by commas. Got {self.arms!r} instead."
                )

    @property
    def arm_names(self) -> list[str]:
        """The arms, in order."""
        return [a.strip() for a in self.arms.split(",") if a.strip()]


def roadmap_like_configurations(
    task_scene: TaskScene, n: int, rng: np.random.Generator
) -> np.ndarray:
    """``n`` configurations from Gaussians around 21 straight-line waypoints (wider mid-way).

    Returns
    -------
    array of float, shape (n, n_joints), inside the arm's joint limits.
    """
    arm = task_scene.arm
    m = 21
    t = np.linspace(0.0, 1.0, m)
    waypoints = task_scene.start + t[:, None] * (task_scene.goal - task_scene.start)
    weight = np.exp(-0.5 * ((np.arange(m) - (m - 1) / 2) / 4.0) ** 2)
    counts = rng.multinomial(n, weight / weight.sum())
    span = np.minimum(arm.upper - arm.lower, 2 * np.pi)
    sigma = span / span.max()
    out = [
        w + rng.normal(size=(c, arm.n_joints)) * sigma * 0.3 * s
        for w, c, s in zip(waypoints, counts, weight, strict=True)
    ]
    return np.clip(np.concatenate(out), arm.lower, arm.upper)


def run(config: Config, *, progress: bool = True) -> BenchResult:
    """Featurise the configurations of every arm, with both backends; one row per arm."""
    result = BenchResult(
        "arm-features",
        f"All arm features of {config.n_configurations} roadmap-like configurations in a random "
        "laptop scene, per arm; the numpy backend on "
        f"{min(config.baseline_configurations, config.n_configurations)} of them.",
        config,
        progress=progress,
    )
    n = config.n_configurations
    for arm in config.arm_names:
        rng = np.random.default_rng(config.seed)
        ts = make_task_scene("laptop", arm, rng=rng, n_obstacles=5)
        q = roadmap_like_configurations(ts, n, rng)
        warmup = timed(lambda ts=ts, q=q: ts.features(q[:64]))  # compiles (or loads) the kernel
        rss0 = psutil.Process().memory_info().rss
        main = timed(lambda ts=ts, q=q: ts.features(q, chunk_size=config.chunk_size))
        rss1 = psutil.Process().memory_info().rss
        feats = main.result
        peak = timed(
            lambda ts=ts, q=q: ts.features(q, chunk_size=config.chunk_size), trace_memory=True
        ).peak_mb
        csr = feats.to_csr()
        nb = min(config.baseline_configurations, n)
        base = timed(
            lambda ts=ts, q=q, nb=nb: ts.features(
                q[:nb], chunk_size=config.chunk_size, backend="numpy"
            ),
            trace_memory=True,
        )
        if not np.array_equal(base.result.bins, feats.bins[:nb]):
            raise HiocError(
                f"the numba and numpy backends disagree on the features of the {arm} arm; the "
                "benchmark is invalid: report it with its seed."
            )
        result.add(
            arm,
            n_configurations=n,
            n_spheres=ts.arm.n_spheres,
            n_self_pairs=int(ts.arm.self_pairs.shape[0]),
            n_boxes=len(ts.scene.boxes),
            n_features=feats.n_features,
            seconds=main.seconds,
            warmup_seconds=warmup.seconds,
            peak_traced_mb=peak,
            rss_growth_mb=(rss1 - rss0) / 2**20,
            bins_mb=feats.bins.nbytes / 2**20,
            csr_mb=(csr.data.nbytes + csr.indices.nbytes + csr.indptr.nbytes) / 2**20,
            baseline="numpy backend (vectorised, no compiled kernel)",
            baseline_configurations=nb,
            baseline_seconds=base.seconds,
            baseline_peak_traced_mb=base.peak_mb,
            speedup_vs_baseline=(base.seconds / nb) / (main.seconds / n),
            numba_threads=numba.get_num_threads(),
        )
    return result
