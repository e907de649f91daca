"""The inference engine: hard and soft cost-to-go, visitation, sampling and path probabilities.

Everything here is about one distribution. For edge costs ``c >= 0`` and a goal node ``g``, the MaxEnt
path distribution from a start ``s`` is

    P(path) = exp(-C(path)) / Z(s),        Z(s) = sum over paths s -> g of exp(-C(path)),

over all paths that start at ``s`` and end on their *first* arrival at ``g`` (the goal is absorbing),
with at most ``horizon`` edges when a horizon is given (Ziebart et al. 2008's finite-horizon form).
``C(path)`` is the sum of the path's edge costs.

One concept a module:

* :mod:`~hioc.planning.hard`: :func:`cost_to_go`, the hard cost-to-go ``J(s) = min C(path)``
  (Dijkstra) and its shortest-path tree; :func:`partial_cost_to_go`, a bounded search for a few nodes;
  :func:`path_union`, the union of their shortest paths.
* :mod:`~hioc.planning.soft`: :func:`soft_cost_to_go`, ``V(s) = -log Z(s)``, solving the soft Bellman
  equation ``V(s) = softmin_{e = (s, t)} (c_e + V(t))``, ``V(g) = 0``;
  :mod:`~hioc.planning.linear`: the scaled linear system behind it and its divergence decision.
* :mod:`~hioc.planning.visits`: :func:`expected_edge_visits`, the forward pass (the MaxEnt gradient
  is demonstrated feature counts minus expected feature counts).
* :mod:`~hioc.planning.sampling`: :func:`soft_policy`, :func:`sample_paths`,
  :func:`most_likely_path`, :func:`path_log_probability`.
* :mod:`~hioc.planning.kernels`: the compiled (numba) loops; :mod:`~hioc.planning.checks`: input
  validation at the boundary.

For an infinite horizon ``Z`` is finite only while the weighted adjacency ``exp(-c)`` has spectral
radius below one; otherwise :func:`soft_cost_to_go` raises :class:`hioc.DivergenceError`. All soft
quantities are computed in log space, shifted by the hard minimum, and warm-started from ``J``.
"""

from hioc.planning.checks import check_costs, check_graph, check_node
from hioc.planning.hard import (
    CostToGo,
    PartialCostToGo,
    PathUnion,
    cost_to_go,
    partial_cost_to_go,
    path_union,
)
from hioc.planning.sampling import (
    most_likely_path,
    path_log_probability,
    sample_paths,
    soft_policy,
)
from hioc.planning.soft import SoftCostToGo, soft_cost_to_go
from hioc.planning.visits import expected_edge_visits

__all__ = [
    "CostToGo",
    "PartialCostToGo",
    "PathUnion",
    "SoftCostToGo",
    "check_costs",
    "check_graph",
    "check_node",
    "cost_to_go",
    "expected_edge_visits",
    "most_likely_path",
    "partial_cost_to_go",
    "path_log_probability",
    "path_union",
    "sample_paths",
    "soft_cost_to_go",
    "soft_policy",
]
