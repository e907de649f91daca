"""Covariant trajectory optimisation: the optimiser, CHOMP's obstacle cost, LTO's learned cost.

See :mod:`hioc.trajopt.core` (metric, update, joint limits), :mod:`hioc.trajopt.obstacles` (CHOMP)
and :mod:`hioc.trajopt.learned` (paper 002, Eq. 5).
"""

from hioc.trajopt.core import (
    DEFAULT_DURATION,
    AccelerationMetric,
    TrajOptResult,
    WaypointCost,
    covariant_descent,
    full_trajectory,
    smooth_perturbations,
    straight_line,
)
from hioc.trajopt.obstacles import (
    SphereObstacleCost,
    box_distance_gradients,
    chomp,
    chomp_penalty,
    sphere_jacobians,
)

__all__ = [
    "DEFAULT_DURATION",
    "AccelerationMetric",
    "SphereObstacleCost",
    "TrajOptResult",
    "WaypointCost",
    "box_distance_gradients",
    "chomp",
    "chomp_penalty",
    "covariant_descent",
    "full_trajectory",
    "smooth_perturbations",
    "sphere_jacobians",
    "straight_line",
]
