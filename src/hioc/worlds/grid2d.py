"""2-D grid worlds with obstacles and radial-basis cost features (paper 000, Sec. 5.1).

A :class:`GridWorld` is a grid graph plus the per-cell features behind its costs, so cost maps can be
drawn as images. The features are ``n_rbf`` Gaussian bumps at random centres and a constant; a cost
weight vector over them gives the cost of entering each cell (times the step length).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hioc._validation import check_param
from hioc.errors import InvalidParameterError
from hioc.graph import Graph

__all__ = ["GridWorld", "random_grid_world"]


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
        RBF width in cells (default: a sixth of the smaller side).
    n_obstacles : int
        Rectangles of blocked cells, each up to a quarter of the side long and 2 cells thick.
    connectivity : {4, 8}
    """
    h, w = shape
    check_param("random_grid_world", "n_rbf", n_rbf, int, 0, None, closed="left")
    check_param("random_grid_world", "n_obstacles", n_obstacles, int, 0, None, closed="left")
    if min(h, w) < 4:
        raise InvalidParameterError(f"shape must be at least 4 x 4 cells; got {shape!r}.")
    width = width or min(h, w) / 6.0
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    centres = np.column_stack([rng.uniform(0, h - 1, n_rbf), rng.uniform(0, w - 1, n_rbf)])
    feats = np.empty((h, w, n_rbf + 1))
    for k, (r0, c0) in enumerate(centres):
        feats[..., k] = np.exp(-((rows - r0) ** 2 + (cols - c0) ** 2) / (2 * width**2))
    feats[..., n_rbf] = 1.0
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
