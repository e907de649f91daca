"""Validation at the engine's boundary: graphs, costs, node ids, horizons and start masses.

Every public engine function runs its inputs through these once, so the solvers and kernels behind
them can assume a clean :class:`hioc.Graph`, float64 costs and in-range node ids.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from hioc.errors import HiocError, InvalidParameterError, NoPathError
from hioc.graph import Graph

__all__ = [
    "SOFT_MAX_COST",
    "check_cost_scale",
    "check_costs",
    "check_count",
    "check_graph",
    "check_horizon",
    "check_iteration",
    "check_node",
    "check_reachable",
    "start_mass",
]


def check_graph(graph: Any) -> Graph:
    """Return ``graph`` if it is a :class:`hioc.Graph`, else raise InvalidParameterError."""
    if not isinstance(graph, Graph):
        raise InvalidParameterError(
            f"graph must be a hioc.Graph; got {type(graph).__name__}. Build one with "
            "hioc.Graph.from_edges, Graph.from_grid or Graph.from_networkx."
        )
    return graph


def check_costs(graph: Graph, costs: Any) -> np.ndarray:
    """Validate edge costs for ``graph``: shape (E,), real, finite, non-negative. Returns float64 (E,).

    Refuses what numpy would convert silently or with a raw error: dicts, sets, generators, strings,
    sparse matrices, complex and non-numeric values.
    """
    check_graph(graph)
    fix = f"pass an array (or list) of {graph.n_edges} real numbers, one per edge"
    if (
        isinstance(costs, (dict, set, frozenset, str, bytes))
        or sp.issparse(costs)
        or (not hasattr(costs, "__len__") and not np.isscalar(costs) and hasattr(costs, "__iter__"))
    ):
        raise InvalidParameterError(f"costs must be an array; got a {type(costs).__name__}: {fix}.")
    try:
        raw = np.asarray(costs)
    except (ValueError, TypeError) as err:
        raise InvalidParameterError(f"costs cannot be read as an array ({err}): {fix}.") from None
    if raw.dtype.kind not in "iuf":
        raise InvalidParameterError(
            f"costs must be real numbers; got an array of dtype {raw.dtype} "
            f"(e.g. {raw.flat[0]!r} first): {fix}."
            if raw.size
            else f"costs must be real numbers; got an empty array of dtype {raw.dtype}: {fix}."
        )
    c = raw.astype(np.float64, copy=False)
    if c.shape != (graph.n_edges,):
        raise InvalidParameterError(
            f"costs must have shape ({graph.n_edges},), one per edge; got {c.shape}."
        )
    if c.size:
        if not np.all(np.isfinite(c)):
            bad = int(np.flatnonzero(~np.isfinite(c))[0])
            raise InvalidParameterError(
                f"costs must be finite; edge {bad} has cost {c[bad]}. Block an edge by removing it "
                "from the graph instead."
            )
        lo = int(np.argmin(c))
        if c[lo] < 0:
            raise InvalidParameterError(
                f"costs must be non-negative; edge {lo} has cost {c[lo]:.6g}. Shift the features or "
                "keep the weights positive (exponentiated gradient or L-BFGS with positive=True)."
            )
    return c


SOFT_MAX_COST = 1e12
"""Largest hard cost-to-go the soft quantities accept: float64 resolves about 1e-4 nats there. Beyond
it, differences of costs, and so probabilities ``exp(-cost)``, are lost to rounding."""


def check_cost_scale(values: np.ndarray, goal: int) -> None:
    """Refuse hard cost-to-go values (N,) too large for float64 to resolve probabilities."""
    finite = values[np.isfinite(values)]
    top = float(finite.max(initial=0.0))
    if top > SOFT_MAX_COST:
        node = int(np.flatnonzero(values == top)[0])
        raise InvalidParameterError(
            f"costs are too large for probabilities: the cheapest path from node {node} to the goal "
            f"{goal} costs {top:.3g}, where float64 numbers are {np.spacing(top):.2g} apart, so "
            f"exp(-cost) of paths cannot be told apart (the limit is {SOFT_MAX_COST:g}). Rescale "
            "the costs (smaller weights or features)."
        )


def check_count(value: Any, name: str, *, minimum: int = 1) -> int:
    """A Python or numpy int (not bool, not float, not str) of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidParameterError(f"{name} must be an int >= {minimum}; got {value!r}.")
    return int(value)


def check_node(
    graph: Graph, node: Any, name: str, error: type[HiocError] = InvalidParameterError
) -> int:
    """Validate a node id of ``graph`` and return it as int.

    ``error`` is the class raised (e.g. InvalidDemonstrationError where the node comes from data).
    """
    check_graph(graph)
    if isinstance(node, bool) or not isinstance(node, (int, np.integer)):
        raise error(f"{name} must be an int node id; got {node!r}.")
    if not 0 <= node < graph.n_nodes:
        raise error(f"{name} node {node} is not a node of the graph (ids 0..{graph.n_nodes - 1}).")
    return int(node)


def check_horizon(horizon: Any) -> int | None:
    """A path-length bound: None (no bound) or a positive int."""
    if horizon is None:
        return None
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise InvalidParameterError(
            f"horizon must be a positive int (the most edges a path may have) or None for no bound; "
            f"got {horizon!r}."
        )
    return int(horizon)


def check_iteration(tol: Any, max_sweeps: Any) -> None:
    """A positive float tolerance and a positive int sweep budget."""
    if isinstance(tol, bool) or not isinstance(tol, (float, int, np.floating)) or not tol > 0:
        raise InvalidParameterError(f"tol must be a positive float; got {tol!r}.")
    if (
        isinstance(max_sweeps, bool)
        or not isinstance(max_sweeps, (int, np.integer))
        or max_sweeps < 1
    ):
        raise InvalidParameterError(f"max_sweeps must be a positive int; got {max_sweeps!r}.")


def start_mass(graph: Graph, start: Any) -> np.ndarray:
    """A start node or start distribution as a mass vector, shape (N,)."""
    if isinstance(start, (int, np.integer)) and not isinstance(start, bool):
        p0 = np.zeros(graph.n_nodes)
        p0[check_node(graph, start, "start")] = 1.0
        return p0
    try:
        raw = np.asarray(start)
        ok = raw.dtype.kind in "iuf" and not isinstance(start, (dict, set, str, bytes))
    except (ValueError, TypeError):
        ok = False
    if not ok:
        raise InvalidParameterError(
            "start must be a node id or a start distribution: a finite, non-negative (N,) array "
            f"with positive total, N={graph.n_nodes}; got {type(start).__name__} {start!r:.60}."
        )
    p0 = raw.astype(np.float64)
    if (
        p0.shape != (graph.n_nodes,)
        or not np.all(np.isfinite(p0))
        or np.any(p0 < 0)
        or p0.sum() <= 0
    ):
        raise InvalidParameterError(
            "start must be a node id or a start distribution: a finite, non-negative (N,) array with "
            f"positive total, N={graph.n_nodes}; got "
            + (f"shape {p0.shape}." if p0.shape != (graph.n_nodes,) else "invalid entries.")
        )
    return p0


def check_reachable(values: np.ndarray, goal: int, horizon: int | None, p0: np.ndarray) -> None:
    """Raise NoPathError if a node with start mass ``p0 > 0`` has infinite soft value."""
    bad = np.flatnonzero((p0 > 0) & ~np.isfinite(values))
    if bad.size:
        within = "" if horizon is None else f" within {horizon} edges"
        raise NoPathError(
            f"the goal {goal} cannot be reached{within} from start node {int(bad[0])}; choose a "
            "start connected to the goal"
            + ("" if horizon is None else " or a longer horizon")
            + "."
        )
