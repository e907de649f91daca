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

from hioc.worlds.arm.distance import (
    clearance,
    scene_distances,
    self_distances,
    sphere_box_distances,
)
from hioc.worlds.arm.features import (
    DEFAULT_GROUPS,
    ArmFeatures,
    HistogramGroup,
    arm_features,
    arm_quantities,
)
from hioc.worlds.arm.ik import IKResult, inverse_kinematics, posture_cost
from hioc.worlds.arm.kinematics import Arm, forward_kinematics, jacobian, sphere_centers
from hioc.worlds.arm.robots import get_arm, panda, wam
from hioc.worlds.arm.scene import Box, Scene, default_table
from hioc.worlds.arm.tasks import (
    TASKS,
    Task,
    TaskScene,
    TrajectoryMetrics,
    evaluate_trajectory,
    interpolate,
    make_task_scene,
    summarize,
)

__all__ = [
    "DEFAULT_GROUPS",
    "TASKS",
    "Arm",
    "ArmFeatures",
    "Box",
    "HistogramGroup",
    "IKResult",
    "Scene",
    "Task",
    "TaskScene",
    "TrajectoryMetrics",
    "arm_features",
    "arm_quantities",
    "clearance",
    "default_table",
    "evaluate_trajectory",
    "forward_kinematics",
    "get_arm",
    "interpolate",
    "inverse_kinematics",
    "jacobian",
    "make_task_scene",
    "panda",
    "posture_cost",
    "scene_distances",
    "self_distances",
    "sphere_box_distances",
    "sphere_centers",
    "summarize",
    "wam",
]
