"""The manipulation tasks of papers 001 and 002, their seeded scene generators and their metrics.

Tasks (paper 002, Sec. 4.1; paper 001, tasks T1-T3):

* ``approach_right`` / ``approach_left``: bring the hand next to the target object, on the robot's
  right (``y < y_target``) or left side of it. The generator starts the hand on the *wrong* side, as
  in paper 002's evaluation, so no method can score near 0 % wrong-side points.
* ``move_can``: carry a can from one spot of the table to another, upright (tool axis down).
* ``laptop``: carry a cup upright and never above the laptop, which lies across the straight path.

Metrics of one trajectory (:func:`evaluate_trajectory`): paper 002's Table 1 (% points in collision,
% points on the wrong side of the target, mean deviation of the end-effector normal from vertical, %
points above electronics) and paper 001's Table 1 (collision-free, completes-task, overall success).
:func:`summarize` turns many of them into the rates and means with standard errors of the tables.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hioc._validation import as_float_array, check_choice, check_param
from hioc.errors import ConvergenceError, InvalidDemonstrationError, InvalidParameterError
from hioc.worlds.arm.distance import scene_distances
from hioc.worlds.arm.features import DOWN, ArmFeatures, angle_deg, arm_features
from hioc.worlds.arm.ik import inverse_kinematics, posture_cost
from hioc.worlds.arm.kinematics import Arm, link_frames
from hioc.worlds.arm.robots import get_arm
from hioc.worlds.arm.scene import Box, Scene

__all__ = [
    "TASKS",
    "Task",
    "TaskScene",
    "TrajectoryMetrics",
    "evaluate_trajectory",
    "interpolate",
    "make_task_scene",
    "summarize",
]


@dataclass(frozen=True)
class Task:
    """What a task asks for.

    Attributes
    ----------
    name : str
    side : {"right", "left"} or None
        Side of the target the hand must approach from (approach tasks).
    upright : bool
        Whether the tool axis must stay vertical (carry tasks).
    avoid_electronics : bool
        Whether the hand must never pass above an electronic object.
    description : str
    """

    name: str
    side: str | None
    upright: bool
    avoid_electronics: bool
    description: str


TASKS: dict[str, Task] = {
    "approach_right": Task(
        "approach_right", "right", False, False, "Approach the target from the right side"
    ),
    "approach_left": Task(
        "approach_left", "left", False, False, "Approach the target from the left side"
    ),
    "move_can": Task("move_can", None, True, False, "Carry a can to the goal, upright"),
    "laptop": Task("laptop", None, True, True, "Carry a cup upright, never above the laptop"),
}


@dataclass(frozen=True, eq=False)
class TaskScene:
    """One problem instance: a task, a scene, and start and goal configurations.

    Parameters
    ----------
    task : Task
    scene : Scene
    start, goal : array of float, shape (n,)
        Joint configurations; both must lie inside the joint limits and be collision-free (every
        sphere at least ``margin`` from every box, no self-collision).
    margin : float
        Clearance (metres) required of start and goal.

    Raises
    ------
    InvalidParameterError
        If start or goal is of the wrong shape, outside the limits, or in collision.
    """

    task: Task
    scene: Scene
    start: np.ndarray
    goal: np.ndarray
    margin: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.task, Task):
            raise InvalidParameterError(
                f"The 'task' of TaskScene must be a Task (one of hioc.worlds.arm.TASKS); got "
                f"{type(self.task).__name__}. Pass TASKS[{self.task!r}] for a built-in task."
            )
        if not isinstance(self.scene, Scene):
            raise InvalidParameterError(
                f"The 'scene' of TaskScene must be a Scene; got {type(self.scene).__name__}."
            )
        check_param("TaskScene", "margin", self.margin, float, 0.0, None, closed="left")
        arm = self.scene.arm
        for name in ("start", "goal"):
            q = arm.check_configurations(getattr(self, name), name)
            if q.shape[0] != 1:
                raise InvalidParameterError(
                    f"{name} for arm {arm.name!r} must be one configuration, shape "
                    f"({arm.n_joints},); got shape {np.shape(getattr(self, name))}."
                )
            clearance = float(scene_distances(self.scene, link_frames(arm, q)[0])[0, -1])
            if clearance < self.margin:
                raise InvalidParameterError(
                    f"The {name} configuration of task {self.task.name!r} is in collision: its "
                    f"smallest sphere distance to the scene or to the arm itself is "
                    f"{clearance:.4f} m (needs >= {self.margin} m). Move the {name} away from the "
                    "objects, or the objects away from it."
                )
            q = q[0].copy()
            q.setflags(write=False)
            object.__setattr__(self, name, q)
        if np.array_equal(self.start, self.goal):
            raise InvalidParameterError(
                f"The start and goal of task {self.task.name!r} are the same configuration; a task "
                "needs a goal to move to (sample_roadmap refuses such a pair too). Pass another "
                "goal."
            )

    @property
    def arm(self) -> Arm:
        """The scene's arm."""
        return self.scene.arm

    @property
    def upright(self) -> np.ndarray:
        """World direction the tool axis should keep (straight down)."""
        return DOWN

    def features(self, q: object, **kwargs: Any) -> ArmFeatures:
        """The :func:`~hioc.worlds.arm.features.arm_features` of ``q`` (N, n) in this task."""
        return arm_features(self.scene, q, start=self.start, upright=self.upright, **kwargs)

    def straight_line(self, n_points: int = 50) -> np.ndarray:
        """The joint-space straight line from start to goal, shape (n_points, n)."""
        return interpolate(np.stack([self.start, self.goal]), n_points)


# ---------------------------------------------------------------------------------------- generator


def make_task_scene(
    task: str,
    arm: str | Arm = "wam",
    *,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    n_obstacles: int | None = None,
    margin: float = 0.02,
    max_tries: int = 40,
) -> TaskScene:
    """A random table-top scene for ``task`` with an IK-placed start and goal.

    The scene has a table, ``n_obstacles`` random boxes (random sizes, positions and yaws), the
    target object and, for ``"laptop"``, a laptop across the straight path. Start and goal hand
    positions are drawn under the task's constraints (approach: the goal beside the target on the
    required side, the start on the wrong side; carry tasks: two spots on opposite sides of the
    table with the tool axis pointing down), and the configurations come from damped-least-squares
    IK from many random seeds, keeping the collision-free solutions (goal: the one closest to the
    start in joint space). Scenes whose start or goal cannot be placed are redrawn.

    Parameters
    ----------
    task : {"approach_right", "approach_left", "move_can", "laptop"}
    arm : str or Arm
        ``"wam"``, ``"panda"`` or a user arm.
    seed : int, optional
        Seed of a fresh generator (ignored when ``rng`` is given).
    rng : numpy.random.Generator, optional
    n_obstacles : int, optional
        Number of random boxes besides the target (and laptop); random in 2..5 when omitted.
    margin : float
        Clearance (metres) required of the start and goal configurations.
    max_tries : int
        Scenes drawn before giving up.

    Returns
    -------
    TaskScene

    Raises
    ------
    ConvergenceError
        If no scene with a reachable, collision-free start and goal was found in ``max_tries``.
    """
    check_choice("make_task_scene", "task", task, tuple(TASKS))
    check_param(
        "make_task_scene", "n_obstacles", n_obstacles, int, 0, 12, closed="both", allow_none=True
    )
    check_param("make_task_scene", "margin", margin, float, 0.0, 0.2, closed="both")
    check_param("make_task_scene", "max_tries", max_tries, int, 1, None, closed="left")
    check_param("make_task_scene", "seed", seed, int, 0, None, closed="left", allow_none=True)
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            "The 'rng' parameter of make_task_scene must be a numpy.random.Generator or None. Got "
            f"{rng!r} instead; pass numpy.random.default_rng(seed), or seed=..."
        )
    arm = get_arm(arm)
    gen = rng if rng is not None else np.random.default_rng(seed)
    spec = TASKS[task]
    for _ in range(max_tries):
        scene, start_pos, goal_pos, start_axis, goal_axis = _draw_scene(spec, arm, gen, n_obstacles)
        start = _place(scene, start_pos, start_axis, gen, margin)
        if start is None:
            continue
        goal = _place(scene, goal_pos, goal_axis, gen, margin, near=start)
        if goal is None:
            continue
        return TaskScene(spec, scene, start, goal, margin)
    raise ConvergenceError(
        f"make_task_scene could not place a collision-free start and goal for task {task!r} with "
        f"arm {arm.name!r} in {max_tries} random scenes; raise max_tries, lower margin or "
        "n_obstacles."
    )


def _draw_scene(
    spec: Task, arm: Arm, rng: np.random.Generator, n_obstacles: int | None
) -> tuple[Scene, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Objects, then start/goal hand positions (3,) and tool axes (3,) or None."""
    objects: list[Box] = []
    if spec.side is not None:
        size = np.array([rng.uniform(0.06, 0.1), rng.uniform(0.06, 0.1), rng.uniform(0.15, 0.25)])
        t = np.array([rng.uniform(0.45, 0.65), rng.uniform(-0.15, 0.15), size[2] / 2])
        objects.append(Box(t, size, rng.uniform(-np.pi, np.pi), name="target"))
        sign = -1.0 if spec.side == "right" else 1.0  # the robot's right is -y
        height = rng.uniform(0.1, 0.2)
        goal = np.array([t[0] + rng.uniform(-0.03, 0.03), t[1] + sign * 0.17, height])
        start = np.array(
            [t[0] + rng.uniform(-0.15, 0.05), t[1] - sign * rng.uniform(0.25, 0.4), height + 0.15]
        )
        start_axis, goal_axis = None, np.array([0.0, -sign, 0.0])
    else:
        side = rng.choice([-1.0, 1.0])
        start = np.array(
            [rng.uniform(0.4, 0.6), side * rng.uniform(0.25, 0.35), rng.uniform(0.2, 0.3)]
        )
        goal = np.array(
            [rng.uniform(0.4, 0.6), -side * rng.uniform(0.25, 0.35), rng.uniform(0.2, 0.3)]
        )
        pad = np.array([goal[0], goal[1], 0.005])
        objects.append(Box(pad, np.array([0.1, 0.1, 0.01]), 0.0, name="goal spot"))
        start_axis = goal_axis = DOWN
        if spec.avoid_electronics:
            mid = 0.5 * (start + goal)
            centre = np.array(
                [mid[0] + rng.uniform(-0.05, 0.05), mid[1] + rng.uniform(-0.05, 0.05)]
            )
            objects.append(
                Box(
                    np.array([centre[0], centre[1], 0.0125]),
                    np.array([0.33, 0.23, 0.025]),
                    rng.uniform(-0.4, 0.4),
                    name="laptop",
                    electronic=True,
                )
            )
    n = int(rng.integers(2, 6)) if n_obstacles is None else n_obstacles
    keep_clear = [start, goal]
    n_fixed = len(objects)  # target / goal spot / laptop; the random boxes are numbered from 1
    attempts = 0
    while len(objects) < (1 + spec.avoid_electronics + n) and attempts < 200:
        attempts += 1
        size = rng.uniform([0.05, 0.05, 0.05], [0.2, 0.2, 0.3])
        centre = np.array([rng.uniform(0.35, 0.95), rng.uniform(-0.55, 0.55), size[2] / 2])
        box = Box(
            centre, size, rng.uniform(-np.pi, np.pi), name=f"box {len(objects) - n_fixed + 1}"
        )
        radius = 0.5 * np.hypot(size[0], size[1])
        if any(
            np.hypot(*(centre[:2] - o.center[:2])) < radius + 0.5 * np.hypot(*o.size[:2]) + 0.03
            for o in objects
        ):
            continue
        if any(
            np.hypot(*(centre[:2] - p[:2])) < radius + 0.12 and p[2] < size[2] + 0.15
            for p in keep_clear
        ):
            continue
        objects.append(box)
    return Scene(arm, tuple(objects), target=0), start, goal, start_axis, goal_axis


def _place(
    scene: Scene,
    position: np.ndarray,
    axis: np.ndarray | None,
    rng: np.random.Generator,
    margin: float,
    *,
    near: np.ndarray | None = None,
    n_seeds: int = 24,
) -> np.ndarray | None:
    """A collision-free IK solution for one hand target, or None."""
    arm = scene.arm
    seeds = rng.uniform(arm.lower, arm.upper, size=(n_seeds, arm.n_joints))
    if near is not None:
        seeds[0] = near
    targets = np.broadcast_to(position, (n_seeds, 3))
    axes = None if axis is None else np.broadcast_to(axis, (n_seeds, 3))
    res = inverse_kinematics(
        arm,
        targets,
        axes=axes,
        q0=seeds,
        rng=rng,
        n_restarts=0,
        max_iter=120,
        tol=2e-3,
        axis_tol=0.03,
    )
    clearance = scene_distances(scene, link_frames(arm, res.q)[0])[:, -1]
    ok = np.flatnonzero(res.success & (clearance >= margin))
    if ok.size == 0:
        return None
    # The most natural pose (posture_cost: joints away from their limits, elbow up and towards
    # the hand); for the goal, closeness to the start in joint space breaks near-ties.
    cost = posture_cost(arm, res.q[ok])
    if near is not None:
        cost = cost + 0.1 * np.linalg.norm((res.q[ok] - near) / (arm.upper - arm.lower), axis=1)
    return res.q[ok[int(np.argmin(cost))]]


# ------------------------------------------------------------------------------------------ metrics


def interpolate(waypoints: object, n_points: int) -> np.ndarray:
    """Piecewise-linear resampling of a joint path to ``n_points`` evenly spaced in arc length.

    Parameters
    ----------
    waypoints : array_like, shape (W, n), W >= 2
    n_points : int, >= 2

    Returns
    -------
    array of float, shape (n_points, n)
    """
    check_param("interpolate", "n_points", n_points, int, 2, None, closed="left")
    w = _check_trajectory(waypoints, None, "waypoints")
    # Arc length is only needed up to a factor, so it is measured on the path divided by a power of
    # two at least its largest magnitude: differences, squares and sums then stay finite for any
    # finite input (they overflow near 1e154 otherwise), and since the factor is a power of two the
    # result is bit-identical to the unscaled computation wherever that one is finite.
    largest = float(np.max(np.abs(w)))
    if largest == 0.0:
        return np.zeros((n_points, w.shape[1]))
    scale = float(np.ldexp(1.0, int(np.frexp(largest)[1])))
    unit = w / scale
    seg = np.linalg.norm(np.diff(unit, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return np.repeat(w[:1], n_points, axis=0)
    u = np.linspace(0.0, s[-1], n_points)
    resampled = np.stack([np.interp(u, s, unit[:, j]) for j in range(w.shape[1])], axis=1)
    resampled *= scale
    return resampled


def _check_trajectory(traj: object, n_joints: int | None, name: str = "trajectory") -> np.ndarray:
    want = "n_joints" if n_joints is None else str(n_joints)
    arr = as_float_array(traj, name, f"(T, {want})", InvalidDemonstrationError)
    if arr.ndim != 2 or arr.shape[0] < 2 or (n_joints is not None and arr.shape[1] != n_joints):
        raise InvalidDemonstrationError(
            f"A {name} must be an array of shape (T, {want}) with T >= 2 points; got shape "
            f"{arr.shape}. Give one row of joint angles per time step."
        )
    if not np.all(np.isfinite(arr)):
        t = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidDemonstrationError(
            f"The {name} holds NaN or inf (first at point {t}); remove or repair those points."
        )
    return arr


@dataclass(frozen=True)
class TrajectoryMetrics:
    """Task metrics of one trajectory (papers 002 and 001, Table 1).

    Attributes
    ----------
    in_collision_pct : float
        % of points where some sphere touches a box or a non-adjacent link.
    wrong_side_pct : float
        % of points with the hand on the wrong side of the target (approach tasks; NaN otherwise).
    normal_deviation_deg : float
        Mean angle between the tool axis and straight down (degrees).
    above_electronics_pct : float
        % of points with the hand above an electronic object.
    final_correct_side : float
        Fraction of the last 25 % of the points on the required side (approach tasks; NaN else).
    max_tilt_deg : float
        Largest angle between the tool axis and its direction at the start (pitch and roll
        together; yaw about the axis does not count).
    reaches_goal : bool
        Whether the hand ends within ``goal_tolerance`` of the goal's hand position.
    collision_free, completes_task, success : bool
        Paper 001's three criteria; ``success = collision_free and completes_task``.
    """

    in_collision_pct: float
    wrong_side_pct: float
    normal_deviation_deg: float
    above_electronics_pct: float
    final_correct_side: float
    max_tilt_deg: float
    reaches_goal: bool
    collision_free: bool
    completes_task: bool
    success: bool

    def to_dict(self) -> dict[str, float | bool]:
        """Plain dict of the fields."""
        return asdict(self)


def evaluate_trajectory(
    task_scene: TaskScene,
    trajectory: object,
    *,
    reference: TrajectoryMetrics | None = None,
    side_fraction: float = 0.75,
    max_tilt_deg: float = 20.0,
    goal_tolerance: float = 0.05,
) -> TrajectoryMetrics:
    """Evaluate a joint trajectory on its task.

    Completing the task (paper 001) means reaching the goal and: for the approach tasks, keeping at
    least ``side_fraction`` of the last 25 % of the points on the required side; for the carry
    tasks, tilting the tool axis by at most ``max_tilt_deg`` from its start direction; for the
    laptop task also never passing above an electronic object. With a ``reference`` (the metrics of
    the human demonstration of the same scene) the thresholds are the reference's own values, as
    in paper 001's held-out test; without it they are the fixed a-priori values of its random
    scenes.

    Parameters
    ----------
    task_scene : TaskScene
    trajectory : array_like, shape (T, n), T >= 2
        Joint configurations along the trajectory (the joint limits are not enforced here).
    reference : TrajectoryMetrics, optional
    side_fraction : float in [0, 1]
    max_tilt_deg : float in [0, 180]
    goal_tolerance : float
        Metres.

    Returns
    -------
    TrajectoryMetrics

    Raises
    ------
    InvalidDemonstrationError
        Wrong shape (not (T, n) with T >= 2) or NaN/inf values.
    """
    if not isinstance(task_scene, TaskScene):
        raise InvalidParameterError(
            "evaluate_trajectory needs a TaskScene (from make_task_scene); got "
            f"{type(task_scene).__name__}."
        )
    if reference is not None and not isinstance(reference, TrajectoryMetrics):
        raise InvalidParameterError(
            "The 'reference' parameter of evaluate_trajectory must be TrajectoryMetrics or None "
            f"(the metrics of the demonstration). Got {type(reference).__name__} instead."
        )
    check_param("evaluate_trajectory", "side_fraction", side_fraction, float, 0, 1, closed="both")
    check_param("evaluate_trajectory", "max_tilt_deg", max_tilt_deg, float, 0, 180, closed="both")
    check_param("evaluate_trajectory", "goal_tolerance", goal_tolerance, float, 0, None)
    arm, scene, task = task_scene.arm, task_scene.scene, task_scene.task
    q = _check_trajectory(trajectory, arm.n_joints)
    frames = link_frames(arm, q)[0]
    geo = scene_distances(scene, frames)
    p = frames[:, -1, :3, 3]
    axis = frames[:, -1, :3, :3] @ arm.tool_axis
    deviation = angle_deg(axis, task_scene.upright)
    tilt = angle_deg(axis, axis[0])
    in_collision = geo[:, -1] < 0.0
    above = geo[:, 5] > 0.5
    goal_frames = link_frames(arm, task_scene.goal[None, :])[0]
    reaches = bool(np.linalg.norm(p[-1] - goal_frames[0, -1, :3, 3]) <= goal_tolerance)
    if task.side is not None:
        dy = p[:, 1] - scene.target_box.center[1]
        wrong = dy > 0 if task.side == "right" else dy < 0
        tail = wrong[math.floor(0.75 * len(wrong)) :]
        final_ok = float(1.0 - tail.mean())
        wrong_pct = 100.0 * float(wrong.mean())
        need = side_fraction if reference is None else reference.final_correct_side
        completes = reaches and final_ok >= need - 1e-12
    else:
        final_ok = wrong_pct = float("nan")
        need_tilt = max_tilt_deg if reference is None else reference.max_tilt_deg
        completes = reaches and float(tilt.max()) <= need_tilt + 1e-9
        if task.avoid_electronics:
            completes = completes and not bool(above.any())
    collision_free = not bool(in_collision.any())
    return TrajectoryMetrics(
        in_collision_pct=100.0 * float(in_collision.mean()),
        wrong_side_pct=wrong_pct,
        normal_deviation_deg=float(deviation.mean()),
        above_electronics_pct=100.0 * float(above.mean()),
        final_correct_side=final_ok,
        max_tilt_deg=float(tilt.max()),
        reaches_goal=reaches,
        collision_free=collision_free,
        completes_task=bool(completes),
        success=bool(collision_free and completes),
    )


def summarize(metrics: Iterable[TrajectoryMetrics]) -> dict[str, float]:
    """Means, standard errors and rates over trajectories, as in the two papers' Table 1.

    Returns
    -------
    dict
        For every percentage/degree field ``f``: ``f`` (mean) and ``f_se`` (standard error of the
        mean, NaN-aware); ``collision_free_pct``, ``completes_task_pct``, ``success_pct`` (rates in
        %); ``n`` (number of trajectories).
    """
    try:
        metrics = list(metrics)
    except TypeError:  # not iterable
        metrics = []
    if len(metrics) == 0 or not all(isinstance(m, TrajectoryMetrics) for m in metrics):
        raise InvalidParameterError("summarize needs a non-empty sequence of TrajectoryMetrics.")
    out: dict[str, float] = {"n": float(len(metrics))}
    for name in (
        "in_collision_pct",
        "wrong_side_pct",
        "normal_deviation_deg",
        "above_electronics_pct",
    ):
        values = np.array([getattr(m, name) for m in metrics], dtype=float)
        finite = values[np.isfinite(values)]
        out[name] = float(finite.mean()) if finite.size else float("nan")
        out[f"{name}_se"] = (
            float(finite.std(ddof=1) / np.sqrt(finite.size)) if finite.size > 1 else float("nan")
        )
    for name in ("collision_free", "completes_task", "success"):
        out[f"{name}_pct"] = 100.0 * float(np.mean([getattr(m, name) for m in metrics]))
    return out
