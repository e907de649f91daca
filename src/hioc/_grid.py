"""The arrays of a 2-D grid world (the body of :meth:`hioc.Graph.from_grid`).

One node per cell (node ``r * width + c``), edges to the free 4- or 8-neighbours; blocked cells stay
nodes without edges. Inputs are checked here, with the messages of ``Graph.from_grid``.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from hioc._graph_arrays import freeze
from hioc._validation import check_choice, check_memory, check_points, param_error, short_repr
from hioc.errors import InvalidGraphError

__all__ = ["grid_arrays"]


def grid_arrays(
    shape: Any,
    cell_features: Any,
    connectivity: Any,
    blocked: Any,
    scale_by_length: Any,
    max_nodes: int,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray]:
    """Checked grid-world arrays for ``Graph.from_edges``.

    Returns
    -------
    n_nodes, tails (E,), heads (E,), edge_features (E, d) or None, node_features (N, d) or None,
    positions (N, 2)
        Edge features (cell features times step length) when ``scale_by_length``, else node
        features; positions are ``(row, column)``.
    """
    owner = "Graph.from_grid"
    if (
        not isinstance(shape, (tuple, list))
        or len(shape) != 2
        or not all(
            isinstance(s, numbers.Integral) and not isinstance(s, (bool, np.bool_)) and s >= 1
            for s in shape
        )
    ):
        raise param_error(owner, "shape", "a (height, width) pair of positive ints", shape)
    check_choice(owner, "connectivity", connectivity, (4, 8))
    if not isinstance(scale_by_length, (bool, np.bool_)):
        raise param_error(owner, "scale_by_length", "a bool", scale_by_length)
    h, w = int(shape[0]), int(shape[1])
    n = h * w
    if n > max_nodes:
        raise param_error(owner, "shape", f"a grid of at most {max_nodes} cells", shape)
    # An 8-connected grid holds up to 8 edges a cell, each with an id, a head and d features.
    check_memory(
        n * (8 * 40.0 + 48.0), f"shape = {shape!r}: a {h} x {w} grid", "Ask for a smaller grid."
    )
    cells = check_points(cell_features, "cell_features", (h, w, "d"), error=InvalidGraphError)
    if cells.shape[2] < 1:
        raise InvalidGraphError(
            f"cell_features must have shape ({h}, {w}, d) with d >= 1; got {cells.shape}."
        )
    cells = cells.reshape(n, -1)
    free = np.ones((h, w), dtype=bool)
    if blocked is not None:
        mask = np.asarray(blocked) if not isinstance(blocked, (str, bytes)) else None
        if mask is None or mask.dtype != np.bool_ or mask.shape != (h, w):
            got = (
                short_repr(blocked)
                if mask is None
                else f"shape {mask.shape} and dtype {mask.dtype}"
            )
            raise InvalidGraphError(
                f"blocked must be a bool array of shape ({h}, {w}), True at obstacle cells; "
                f"got {got}. Convert a 0/1 mask with mask.astype(bool)."
            )
        free = ~mask
    moves = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if connectivity == 8:
        moves += [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    rows, cols = np.mgrid[0:h, 0:w]
    tails, heads, lengths = [], [], []
    for dr, dc in moves:
        r2, c2 = rows + dr, cols + dc
        ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        ok[ok] &= free[rows[ok], cols[ok]] & free[r2[ok], c2[ok]]
        tails.append((rows * w + cols)[ok])
        heads.append((r2 * w + c2)[ok])
        lengths.append(np.full(int(ok.sum()), np.hypot(dr, dc)))
    tails_a = np.concatenate(tails)
    heads_a = np.concatenate(heads)
    positions = np.column_stack([rows.ravel(), cols.ravel()]).astype(np.float64)
    if scale_by_length:
        feats = cells[heads_a] * np.concatenate(lengths)[:, None]
        return n, tails_a, heads_a, feats, None, freeze(positions)
    return n, tails_a, heads_a, None, cells, freeze(positions)
