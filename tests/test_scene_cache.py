"""The bounded cache of opened scene folders: hits, eviction by bytes, and rewritten folders."""

from __future__ import annotations

import numpy as np
import pytest

import hioc
from hioc.estimators.manipulation import SceneGraph, multi_scene_objective
from hioc.estimators.scene_cache import SceneCache, scene_cache


def _write(folder, seed):
    rng = np.random.default_rng(seed)
    g = hioc.Graph.from_grid((5, 5), np.ones((5, 5, 1)), connectivity=4)
    bins = rng.integers(0, 3, (g.n_nodes, 2)).astype(np.uint8)
    offsets = np.array([0, 3, 6])
    path = np.array([0, 1, 2, 7, 12])
    return SceneGraph.write(folder, g, bins, offsets, 0, 12, [path], f"s{seed}")


@pytest.fixture(autouse=True)
def _fresh_cache():
    budget = scene_cache.budget
    scene_cache.clear()
    yield
    scene_cache.budget = budget
    scene_cache.clear()


def test_a_second_load_is_the_same_scene_and_a_rewrite_is_opened_afresh(tmp_path):
    s = _write(tmp_path / "a", 0)
    first = s.load_bins()
    assert s.load_bins() is first and len(scene_cache) == 1
    s2 = _write(tmp_path / "a", 1)  # the same folder, new contents
    again = s2.load_bins()
    assert again is not first
    np.testing.assert_array_equal(again[1], np.load(tmp_path / "a" / "bins.npy"))
    assert not np.array_equal(again[1], first[1])


def test_the_objective_is_the_same_from_the_cache_and_without_it(tmp_path):
    scenes = [_write(tmp_path / f"s{i}", i) for i in range(3)]
    w = np.random.default_rng(5).uniform(0.5, 1.5, 6)
    scene_cache.budget = 0  # off: every scene opened from disk
    cold = multi_scene_objective(w, scenes)
    assert len(scene_cache) == 0
    scene_cache.budget = 1 << 30
    warm = [multi_scene_objective(w, scenes) for _ in range(2)]
    assert len(scene_cache) == 3
    for nll, grad in warm:
        assert nll == cold[0]
        np.testing.assert_array_equal(grad, cold[1])


def test_eviction_keeps_the_bytes_within_the_budget_least_recently_used_first(tmp_path):
    cache = SceneCache(budget=250)
    for name in "abc":
        (tmp_path / name).mkdir()
        (tmp_path / name / "meta.json").write_text(name)
    stamps = {n: cache.stamp(tmp_path / n) for n in "abc"}
    cache.put(tmp_path / "a", stamps["a"], "A", 100)
    cache.put(tmp_path / "b", stamps["b"], "B", 100)
    assert cache.get(tmp_path / "a", stamps["a"]) == "A"  # a is now the most recent
    cache.put(tmp_path / "c", stamps["c"], "C", 100)  # evicts b, the least recently used
    assert cache.get(tmp_path / "b", stamps["b"]) is None
    assert cache.get(tmp_path / "a", stamps["a"]) == "A" and cache.nbytes == 200
    cache.put(tmp_path / "a", stamps["a"], "big", 300)  # too big: not kept, the old entry gone
    assert cache.get(tmp_path / "a", stamps["a"]) is None and cache.nbytes == 100
    (tmp_path / "c" / "meta.json").write_text("changed")  # a rewritten folder: stale, dropped
    assert cache.get(tmp_path / "c", cache.stamp(tmp_path / "c")) is None and len(cache) == 0


def test_the_default_budget_comes_from_the_environment(monkeypatch):
    from hioc.errors import InvalidParameterError
    from hioc.estimators.scene_cache import ENV_BUDGET, default_budget

    monkeypatch.delenv(ENV_BUDGET, raising=False)
    assert default_budget() == 256 * 2**20 == SceneCache().budget
    monkeypatch.setenv(ENV_BUDGET, "4096")
    assert SceneCache().budget == 4096 * 2**20 and SceneCache(budget=7).budget == 7
    monkeypatch.setenv(ENV_BUDGET, "0")
    assert default_budget() == 0
    for bad in ("-1", "2.5", "lots"):
        monkeypatch.setenv(ENV_BUDGET, bad)
        with pytest.raises(InvalidParameterError, match=f"{ENV_BUDGET} must be a whole number"):
            default_budget()
