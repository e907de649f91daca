"""The planning benchmark runs end to end on a small graph and its numpy baselines agree with hioc."""

from __future__ import annotations

import numpy as np
import pytest

from hioc.bench.planning import Config
from hioc.errors import InvalidParameterError


@pytest.mark.xdist_group("quick-bench-planning")  # shares tests/test_runs.py's quick run
def test_planning_benchmark_small(tmp_path, quick_run):
    result = quick_run("bench", "planning")  # Config.quick(): 20,000 nodes, k = 10
    rows = {r["name"]: r for r in result.rows}
    assert rows["problem"]["n_nodes"] == Config.quick().n_nodes
    soft = rows["soft values to 1e-08, repeated call (layout cached)"]
    assert soft["max_abs_difference"] < 1e-6
    assert soft["max_abs_difference_to_dijkstra_start"] < 1e-7
    assert rows["expected visits"]["max_abs_difference"] < 1e-8
    grad = rows["one MaxEnt gradient, repeated call (layout cached)"]
    assert grad["max_abs_gradient_difference"] < 1e-5
    assert rows["one MaxEnt gradient, warm-started (inside a fit)"]["nll_difference_to_cold"] < 1e-6
    assert rows["divergence detected (node costs 0.5-2)"]["detected"]
    finite = next(r for r in result.rows if r["name"].startswith("finite horizon H=10: soft"))
    assert not finite["dijkstra_in_pass"]
    assert sum(r["name"].startswith("threads") for r in result.rows) == 6
    assert next(r for r in result.rows if r["name"].startswith("small problem"))["speedup"] > 0
    paths = result.write(tmp_path)
    assert all(p.stat().st_size > 0 for p in paths)


def test_roadmap_bench_counts_the_shared_neighbours_of_every_row():
    from hioc.bench.roadmap import Config, _shared_per_row

    rng = np.random.default_rng(2)
    a = np.stack([rng.permutation(40)[:6] for _ in range(30)])
    b = np.stack([rng.permutation(40)[:6] for _ in range(30)])
    want = [len(set(x) & set(y)) for x, y in zip(a.tolist(), b.tolist(), strict=True)]
    assert _shared_per_row(a, b).tolist() == want
    assert _shared_per_row(a, a).tolist() == [6] * 30
    assert Config(knn_eps="").eps_values == [] and Config().eps_values == [0.25, 0.5, 1.0]
    for bad in ("0", "-1,0.5", "x"):
        with pytest.raises(InvalidParameterError, match="knn_eps must be comma-separated"):
            Config(knn_eps=bad)
