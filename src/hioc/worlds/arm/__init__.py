"""The 7-DOF arm world of papers 001 and 002: kinematics, sphere models, scenes, features, tasks.

* :mod:`~hioc.worlds.arm.kinematics`: :class:`Arm` (DH table in either convention, limits,
  spheres), batched :func:`forward_kinematics`, :func:`jacobian`, damped-least-squares
  :func:`inverse_kinematics`.
* :mod:`~hioc.worlds.arm.robots`: the Barrett WAM (:func:`wam`), the Franka Panda (:func:`panda`).
* :mod:`~hioc.worlds.arm.scene`: :class:`Box` and :class:`Scene` (table, objects, target).
* :mod:`~hioc.worlds.arm.distance`: exact sphere-box and self-collision signed distances.
* :mod:`~hioc.worlds.arm.features`: the ~100 binary histogram features of paper 002, Sec. 4.1.
* :mod:`~hioc.worlds.arm.tasks`: the four tasks, their seeded scene generators and Table 1 metrics.
"""

from hioc.worlds.arm.distance import scene_distances, self_distances, sphere_box_distances
from hioc.worlds.arm.features import (
    DEFAULT_GROUPS,
    ArmFeatures,
    HistogramGroup,
    arm_features,
    arm_quantities,
)
from hioc.worlds.arm.kinematics import (
    Arm,
    IKResult,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    sphere_centers,
)
from hioc.worlds.arm.robots import get_arm, panda, wam
from hioc.worlds.arm.scene import Box, Scene, default_table

__all__ = [
    "DEFAULT_GROUPS",
    "Arm",
    "ArmFeatures",
    "Box",
    "HistogramGroup",
    "IKResult",
    "Scene",
    "arm_features",
    "arm_quantities",
    "default_table",
    "forward_kinematics",
    "get_arm",
    "inverse_kinematics",
    "jacobian",
    "panda",
    "scene_distances",
    "self_distances",
    "sphere_box_distances",
    "sphere_centers",
    "wam",
]
