"""Benchmark: all arm features for a 210,000-configuration graph (paper 002's M), per arm.

Configurations are drawn the way the roadmap of paper 002 (Algorithm 1) places its nodes: Gaussians
around the 21 waypoints of the straight line from start to goal, clipped to the joint limits, in a
random laptop scene. For each arm the benchmark prints one JSON line with the problem size, the time
of :func:`hioc.worlds.arm.arm_features` (compiled kernel, after a warm-up call that compiles it),
the peak Python-heap memory during the call (tracemalloc, which sees numpy's buffers), the size of
the compact features and of their CSR one-hot expansion, and the ratio against the plain-numpy
backend measured in the same run on a ``--baseline-n`` subset (per configuration).

    python benchmarks/bench_arm_features.py [--n 210000] [--baseline-n 21000] [--arms wam panda]
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc

import numba
import numpy as np
import psutil

from hioc.worlds.arm.tasks import make_task_scene


def roadmap_like_configurations(task_scene, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` configurations from Gaussians around 21 straight-line waypoints (wider mid-way)."""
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


def measure(fn, *args, **kwargs):
    """(result, seconds, peak traced bytes) of one call."""
    tracemalloc.start()
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return result, seconds, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=210_000)
    parser.add_argument("--baseline-n", type=int, default=21_000)
    parser.add_argument("--arms", nargs="+", default=["wam", "panda"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chunk-size", type=int, default=4096)
    args = parser.parse_args()
    for arm in args.arms:
        rng = np.random.default_rng(args.seed)
        ts = make_task_scene("laptop", arm, rng=rng, n_obstacles=5)
        q = roadmap_like_configurations(ts, args.n, rng)
        t0 = time.perf_counter()
        ts.features(q[:64])  # compile (or load the cached compilation of) the kernel
        warmup = time.perf_counter() - t0
        rss0 = psutil.Process().memory_info().rss
        feats, seconds, peak = measure(ts.features, q, chunk_size=args.chunk_size)
        rss1 = psutil.Process().memory_info().rss
        csr = feats.to_csr()
        nb = min(args.baseline_n, args.n)
        base, base_seconds, base_peak = measure(
            ts.features, q[:nb], chunk_size=args.chunk_size, backend="numpy"
        )
        if not np.array_equal(base.bins, feats.bins[:nb]):
            raise SystemExit("numba and numpy backends disagree; the benchmark is invalid")
        per_cfg, base_per_cfg = seconds / args.n, base_seconds / nb
        record = {
            "benchmark": "arm_features",
            "arm": arm,
            "n_configurations": args.n,
            "n_spheres": ts.arm.n_spheres,
            "n_self_pairs": int(ts.arm.self_pairs.shape[0]),
            "n_boxes": len(ts.scene.boxes),
            "n_features": feats.n_features,
            "seconds": round(seconds, 3),
            "warmup_seconds": round(warmup, 3),
            "peak_traced_mb": round(peak / 2**20, 2),
            "rss_growth_mb": round((rss1 - rss0) / 2**20, 2),
            "bins_mb": round(feats.bins.nbytes / 2**20, 2),
            "csr_mb": round((csr.data.nbytes + csr.indices.nbytes + csr.indptr.nbytes) / 2**20, 2),
            "baseline": "numpy backend (vectorised, no compiled kernel)",
            "baseline_n": nb,
            "baseline_seconds": round(base_seconds, 3),
            "baseline_peak_traced_mb": round(base_peak / 2**20, 2),
            "speedup_vs_baseline": round(base_per_cfg / per_cfg, 2),
            "numba_threads": numba.get_num_threads(),
        }
        print(json.dumps(record), flush=True)


if __name__ == "__main__":
    main()
