"""2-D grid worlds with obstacles and radial-basis cost features (paper 000, Sec. 5.1).

A :class:`GridWorld` is a grid graph plus the per-cell features behind its costs, so cost maps can be
drawn as images. The features are ``n_rbf`` Gaussian bumps at random centres and a constant; a cost
weight vector over them gives the cost of entering each cell (times the step length).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.errors import InvalidParameterError
from hioc.graph import Graph

__all__ = ["GridWorld", "random_grid_world", "rbf_features"]


@dataclass(frozen=True, eq=False)
class GridWorld:
    """A grid graph with its cell features.

    Attributes
    ----------
    graph : Graph
        8- or 4-connected grid; node ``r * width + c`` is cell ``(r, c)``.
    cell_features : array of float, shape (height, width, d)
        Feature ``d - 1`` is the constant 1.
    blocked : array of bool, shape (height, width)
        Obstacle cells.
    centres : array of float, shape (n_rbf, 2)
        RBF centres in (row, col) cell units.
    """

    graph: Graph
    cell_features: np.ndarray
    blocked: np.ndarray
    centres: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape

    def cost_map(self, weights: np.ndarray) -> np.ndarray:
        """Cost of entering every cell, shape (height, width); NaN on obstacles."""
        out = self.cell_features @ np.asarray(weights, dtype=np.float64)
        return np.where(self.blocked, np.nan, out)

    def free_cells(self) -> np.ndarray:
        """Node ids of the free cells."""
        return np.flatnonzero(~self.blocked.ravel())

    def cell(self, node: int) -> tuple[int, int]:
        """(row, col) of a node."""
        return divmod(int(node), self.shape[1])


def rbf_features(shape: tuple[int, int], centres: Any, width: float) -> np.ndarray:
    """Radial basis features of every cell plus a constant, shape (height, width, n_rbf + 1).

    Feature ``k < n_rbf`` of cell ``(r, c)`` is ``exp(-((r - r_k)^2 + (c - c_k)^2) / (2 width^2))``
    for the centre ``mu_k = (r_k, c_k)``; the last feature is the constant 1.

    Parameters
    ----------
    shape : (height, width)
        Grid size in cells, both positive ints.
    centres : array of float, shape (n_rbf, 2)
        RBF centres in (row, col) cell units (``n_rbf`` may be 0).
    width : float
        RBF width (standard deviation) in cells, > 0.

    Returns
    -------
    array of float, shape (height, width, n_rbf + 1)
    """
    h, w = _check_shape("rbf_features", shape, 1)
    mu = np.asarray(centres, dtype=np.float64)
    if mu.ndim != 2 or mu.shape[1] != 2 or not np.all(np.isfinite(mu)):
        raise InvalidParameterError(
            f"centres must be a finite array of shape (n_rbf, 2), (row, col) per centre; got "
            f"shape {mu.shape}" + ("." if mu.ndim == 2 and mu.shape[1] == 2 else "; reshape it.")
        )
    check_param("rbf_features", "width", width, float, 0.0, None)  # refuses inf and NaN too
    rows, cols = np.mgrid[0:h, 0:w]
    d2 = (rows[..., None] - mu[:, 0]) ** 2 + (cols[..., None] - mu[:, 1]) ** 2
    return np.concatenate([np.exp(-d2 / (2 * width**2)), np.ones((h, w, 1))], axis=2)


def _check_shape(owner: str, shape: Any, low: int) -> tuple[int, int]:
    """``shape`` as ``(height, width)``, both ints >= ``low``, or InvalidParameterError."""
    ok = (
        isinstance(shape, (tuple, list))
        and len(shape) == 2
        and all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in shape)
    )
    if not ok or min(shape) < low:
        raise InvalidParameterError(
            f"The 'shape' parameter of {owner} must be a pair (height, width) of ints >= {low}. "
            f"Got {shape!r} instead; e.g. shape=(16, 16)."
        )
    return int(shape[0]), int(shape[1])


def random_grid_world(
    shape: tuple[int, int],
    n_rbf: int,
    rng: np.random.Generator,
    *,
    width: float | None = None,
    n_obstacles: int = 4,
    connectivity: int = 8,
) -> GridWorld:
    """A grid with ``n_obstacles`` random rectangular obstacles and ``n_rbf`` RBF features + constant.

    Parameters
    ----------
    shape : (height, width)
    n_rbf : int
        Number of radial basis features, ``exp(-|x - mu_k|^2 / (2 width^2))``.
    rng : numpy.random.Generator
    width : float, optional
        RBF width in cells, > 0 (default ``None``: a sixth of the smaller side).
    n_obstacles : int
        Rectangles of blocked cells, each up to a quarter of the side long and 2 cells thick.
    connectivity : {4, 8}
    """
    h, w = _check_shape("random_grid_world", shape, 4)
    check_param("random_grid_world", "n_rbf", n_rbf, int, 0, None, closed="left")
    check_param("random_grid_world", "n_obstacles", n_obstacles, int, 0, None, closed="left")
    check_param("random_grid_world", "width", width, float, 0.0, None, allow_none=True)
    width = min(h, w) / 6.0 if width is None else float(width)
    centres = np.column_stack([rng.uniform(0, h - 1, n_rbf), rng.uniform(0, w - 1, n_rbf)])
    feats = rbf_features((h, w), centres, width)
    blocked = np.zeros((h, w), dtype=bool)
    for _ in range(n_obstacles):
        length = int(rng.integers(max(2, min(h, w) // 8), max(3, min(h, w) // 4) + 1))
        r, c = int(rng.integers(2, h - 2)), int(rng.integers(2, w - 2))
        if rng.random() < 0.5:
            blocked[r : r + 2, c : c + length] = True
        else:
            blocked[r : r + length, c : c + 2] = True
    graph = Graph.from_grid((h, w), feats, connectivity=connectivity, blocked=blocked)
    return GridWorld(graph, feats, blocked, centres)
