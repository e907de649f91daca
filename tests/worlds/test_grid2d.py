"""hioc.worlds.grid2d: RBF cell features and random grid worlds (paper 000, Sec. 5.1)."""

from __future__ import annotations

import numpy as np
import pytest

from hioc.errors import InvalidParameterError
from hioc.worlds.grid2d import random_grid_world, rbf_features


def test_rbf_features_match_the_formula_cell_by_cell():
    centres = np.array([[0.0, 0.0], [2.5, 4.0], [-1.0, 7.5]])
    width = 1.7
    feats = rbf_features((4, 6), centres, width)
    assert feats.shape == (4, 6, 4)
    for r in range(4):
        for c in range(6):
            for k, (r0, c0) in enumerate(centres):
                ref = np.exp(-((r - r0) ** 2 + (c - c0) ** 2) / (2 * width**2))
                assert feats[r, c, k] == pytest.approx(ref, rel=1e-14)
            assert feats[r, c, 3] == 1.0
    assert feats[0, 0, 0] == 1.0  # a bump is 1 at its centre
    assert rbf_features((3, 2), np.zeros((0, 2)), 1.0).shape == (3, 2, 1)  # only the constant


def test_random_grid_world_uses_rbf_features_and_keeps_its_draws():
    world = random_grid_world((12, 10), 5, np.random.default_rng(4), width=2.0)
    np.testing.assert_array_equal(world.cell_features, rbf_features((12, 10), world.centres, 2.0))
    # The default width is a sixth of the smaller side; the same seed gives the same world.
    a = random_grid_world((12, 18), 3, np.random.default_rng(5))
    b = random_grid_world((12, 18), 3, np.random.default_rng(5), width=2.0)
    np.testing.assert_array_equal(a.cell_features, b.cell_features)
    np.testing.assert_array_equal(a.blocked, b.blocked)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"shape": 5}, r"'shape' parameter of random_grid_world must be a pair .* Got 5 instead"),
        ({"shape": (5,)}, r"'shape' .* Got \(5,\) instead"),
        ({"shape": (5, 5.0)}, r"'shape' .* ints >= 4\. Got \(5, 5\.0\) instead"),
        ({"shape": (3, 8)}, r"'shape' .* ints >= 4\. Got \(3, 8\) instead"),
        ({"width": 0}, r"'width' parameter of random_grid_world must be a float in \(0\.0, inf\)"),
        ({"width": -1.0}, r"'width' .* Got -1\.0 instead"),
        ({"width": "wide"}, r"'width' .* Got 'wide' instead"),
    ],
)
def test_random_grid_world_rejects_bad_shape_and_width(kwargs, match):
    args = {"shape": (8, 8), "n_rbf": 3, "rng": np.random.default_rng(0), **kwargs}
    with pytest.raises(InvalidParameterError, match=match):
        random_grid_world(**args)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (((0, 4), np.zeros((1, 2)), 1.0), r"'shape' parameter of rbf_features"),
        (((4, 4), np.zeros((2, 3)), 1.0), r"centres must be .* shape \(n_rbf, 2\)"),
        (((4, 4), np.full((1, 2), np.nan), 1.0), "centres must be a finite array"),
        (((4, 4), np.zeros((1, 2)), 0.0), r"'width' parameter of rbf_features"),
        (((4, 4), np.zeros((1, 2)), np.inf), r"'width' .* \(0\.0, inf\)\. Got inf instead"),
    ],
)
def test_rbf_features_rejects_bad_input(args, match):
    with pytest.raises(InvalidParameterError, match=match):
        rbf_features(*args)
