"""hioc reproduce manipulation-heldout: the held-out comparison and its diagnostics (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from hioc.errors import InvalidParameterError
from hioc.experiments.manipulation_heldout import Config


def test_config_names_the_bad_value():
    with pytest.raises(InvalidParameterError, match="'tasks' field .* names 'lapto'"):
        Config(tasks="laptop,lapto")
    with pytest.raises(InvalidParameterError, match="n_scenes"):
        Config(n_scenes=5)
    with pytest.raises(InvalidParameterError, match="l2_grid"):
        Config(l2_grid="0.1,x")


def test_quick_result_is_consistent(quick_run):
    result = quick_run("reproduce", "manipulation-heldout")
    (task,) = result.tasks
    assert task["n_train"] + task["n_test"] == result.config.n_scenes
    (size,) = task["sizes"]
    held = size["heldout"]
    diff = np.asarray(held["per_scene"])
    assert diff.size == task["n_test"]
    # The paired difference is the difference of the two models' means, and the wins count it.
    assert held["difference"][0] == pytest.approx(held["model"][0] - held["constant"][0])
    assert held["model_wins"] == int(np.sum(diff > 0))
    # Every test demonstration belongs to exactly one user.
    assert sum(u["n"] for u in size["per_user"].values()) == task["n_test"]
    # Projected paths run from the start node to the goal node: at least two nodes.
    assert size["projected_nodes"][0] >= 2
    assert "| laptop | 300 |" in result.to_markdown()
