"""Array checks behind :class:`hioc.graph.Graph`: node ids, features, and freezing arrays.

A graph keeps its arrays read-only; :func:`frozen` returns an array nobody can write (the caller's
own when it already is frozen all the way down, else a copy), :func:`freeze` makes a fresh array
read-only in place.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
import scipy.sparse as sp

from hioc._validation import as_float_array, as_int_array, short_repr
from hioc.errors import HiocError, InvalidGraphError

__all__ = [
    "attribute_value",
    "check_features",
    "check_ids",
    "freeze",
    "frozen",
    "graph_ids",
    "is_frozen",
]


def check_ids(name: str, ids: np.ndarray, n_nodes: int) -> None:
    if ids.size == 0:
        return
    lo, hi = int(ids.min()), int(ids.max())
    if lo < 0 or hi >= n_nodes:
        bad = lo if lo < 0 else hi
        raise InvalidGraphError(
            f"{name} holds node id {bad}, outside 0..{n_nodes - 1}; node ids must be in range."
        )


@numba.njit(cache=True, nogil=True)
def rows_well_formed(
    indptr: np.ndarray, heads: np.ndarray, n_nodes: int
) -> bool:  # pragma: no cover
    """True when ``indptr`` runs from 0 to ``heads.size`` without decreasing and every row's heads
    lie in ``0..n_nodes-1`` and strictly increase (sorted, no parallel edges): the CSR checks of
    :class:`hioc.Graph` in one pass over the arrays, without temporaries (a 4.2M-edge graph: ~2 ms
    against ~6 ms for the numpy form, which still runs where this says False, to name the fault).
    """
    n = indptr.shape[0] - 1
    if n < 0 or indptr[0] != 0 or indptr[n] != heads.shape[0]:
        return False
    for s in range(n):
        if indptr[s + 1] < indptr[s]:
            return False
    for s in range(n):
        prev = -1
        for e in range(indptr[s], indptr[s + 1]):
            h = heads[e]
            if h <= prev or h >= n_nodes:  # h < 0 fails h <= prev at the row's first edge
                return False
            prev = h
    return True


def raise_csr_fault(indptr: np.ndarray, heads: np.ndarray, n_nodes: int) -> None:
    """Raise the error naming what :func:`rows_well_formed` found wrong with a CSR (its slow
    form: temporaries of the edges' size, run only for a graph that is refused)."""
    n_edges = heads.size
    if int(indptr[0]) != 0 or int(indptr[-1]) != n_edges or np.any(indptr[1:] < indptr[:-1]):
        raise InvalidGraphError(
            f"indptr must start at 0, be non-decreasing and end at the number of edges "
            f"({n_edges}); got indptr[0]={indptr[0]}, indptr[-1]={indptr[-1]}."
        )
    check_ids("heads", heads, n_nodes)
    # Within a row heads strictly increase (sorted, no parallel edges): neighbours compared,
    # pairs across a row boundary exempt.
    rising = heads[1:] > heads[:-1]
    bounds = np.asarray(indptr[1:-1])
    rising[bounds[(bounds > 0) & (bounds < n_edges)] - 1] = True
    bad = np.flatnonzero(~rising)
    if np.any(heads[bad] > heads[bad + 1]):
        raise InvalidGraphError(
            "heads must be sorted increasingly within each row; build the graph with "
            "Graph.from_edges, which sorts them."
        )
    if bad.size:
        e = int(bad[0])
        tail = int(np.searchsorted(indptr, e, side="right")) - 1
        raise InvalidGraphError(
            f"parallel edges are not supported: edges {e} and {e + 1} both run from node "
            f"{tail} to node {int(heads[e])}. Merge them into one edge (for example keep the "
            "cheaper one)."
        )
    raise InvalidGraphError("indptr and heads do not form a valid CSR graph.")  # not reached


def graph_ids(
    name: str, values: Any, expected: str, error: type[HiocError] = InvalidGraphError
) -> np.ndarray:
    """Node ids or row pointers as an integer array (see :func:`hioc._validation.as_int_array`)."""
    return as_int_array(values, name, expected, error)


def attribute_value(data: dict, attr: str, where: str, attrs: Sequence[str]) -> float:
    if attr not in data:
        raise InvalidGraphError(
            f"{where} has no attribute {attr!r}; every one needs all of {list(attrs)}."
        )
    value = data[attr]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidGraphError(
            f"attribute {attr!r} of {where} must be a real number; got {short_repr(value)}."
        )
    return float(value)


def is_frozen(a: np.ndarray) -> bool:
    """True when no array in ``a``'s chain of bases can be written: nobody can change its data.

    A read-only memory map of a file (``np.load(path, mmap_mode="r")``) counts as frozen: no
    Python object can write through it, and the files hioc maps (scene folders,
    :class:`hioc.estimators.manipulation.SceneGraph`) are written once and replaced whole, never
    rewritten in place. Sharing it spares a reopened 4.2M-edge scene a 17 MB copy of its heads
    (5.7 ms) at every evaluation. Whoever rewrites such a file in place through another mapping
    while a Graph holds it must build the Graph again."""
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        if isinstance(a, np.memmap) and a.mode == "r":
            return True
        a = a.base
    return a is None or isinstance(a, bytes)


def frozen(a: np.ndarray, dtype: Any) -> np.ndarray:
    """A read-only ``dtype`` array equal to ``a``: ``a`` itself when frozen, else the graph's copy."""
    out = a.astype(dtype, copy=False)
    if out is a and not is_frozen(a):
        out = a.copy()
    out.flags.writeable = False
    return out


def freeze(value: Any) -> Any:
    """Make an array (or a sparse matrix's arrays, or a tuple's arrays) read-only, in place."""
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif sp.issparse(value):
        for part in (value.data, value.indices, value.indptr):
            part.flags.writeable = False
    elif isinstance(value, tuple):
        for part in value:
            freeze(part)
    return value


def check_features(name: str, features: Any, n_rows: int, rows: str) -> np.ndarray | sp.csr_matrix:
    if sp.issparse(features):
        if features.dtype.kind not in "iuf":
            raise InvalidGraphError(
                f"{name} must hold int or float values; got a sparse matrix of dtype {features.dtype}."
            )
        shared = (
            all(is_frozen(a) for a in (features.data, features.indices, features.indptr))
            if features.format == "csr"
            else False
        )
        features = sp.csr_matrix(features, dtype=np.float64, copy=not shared)
        if not features.has_canonical_format:
            features = features.copy()
            features.sum_duplicates()  # sorted indices, no duplicates: nothing sorts in place later
        values = features.data
    else:
        features = as_float_array(features, name, f"({rows}, d)", InvalidGraphError)
        if features.ndim == 1:
            features = features[:, None]
        values = features
    if features.ndim != 2 or features.shape[0] != n_rows or features.shape[1] < 1:
        raise InvalidGraphError(
            f"{name} must have shape ({n_rows}, d) with d >= 1; got {features.shape}."
        )
    if not np.all(np.isfinite(values)):
        raise InvalidGraphError(
            f"{name} holds non-finite values (NaN or inf); features must be finite."
        )
    if sp.issparse(features):
        return freeze(features)
    return frozen(features, np.float64)
