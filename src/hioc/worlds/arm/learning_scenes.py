"""Task scenes that need learning: the naive answers (straight line, collision-only) fail on them.

:func:`hioc.worlds.arm.make_task_scene` draws the tasks of paper 002, but in some of its scenes the
joint-space straight line already completes the task (``move_can``: the hand goes from one spot to
the other with the tool axis nearly vertical, 0.4 deg normal deviation, no collision). Paper 002's
tasks were hard for an obstacle-avoiding planner (CHOMP: 57 % wrong side, 13 deg deviation, 17 %
above the laptop, Table 1), so the scenes used for learning add what makes the naive answers fail:

* a **barrier** across the straight line: a box that the hand of the straight-line motion passes
  through (at the middle of the hand's path), so the straight line collides and any planner has to
  choose a way around it (in front, behind or over: several homotopy classes);
* the **start on the wrong side** of the target for the approach tasks (already so in
  ``make_task_scene``) and the **laptop on the direct route** for the laptop task (also already so).

A collision-only planner (:func:`hioc.worlds.arm.demonstrators.collision_only_trajectory`) then
goes around the barrier by the cheapest way in joint space, which tilts the tool and may pass over
the laptop or stay on the wrong side; :func:`naive_metrics` reports both baselines so this is
visible.
"""

from __future__ import annotations

import numpy as np

from hioc._validation import check_choice, check_param
from hioc.errors import ConvergenceError, InvalidParameterError
from hioc.worlds.arm.distance import scene_distances
from hioc.worlds.arm.kinematics import link_frames
from hioc.worlds.arm.robots import get_arm
from hioc.worlds.arm.scene import Box
from hioc.worlds.arm.tasks import TASKS, TaskScene, make_task_scene

__all__ = ["add_barrier", "make_learning_scene"]


def add_barrier(
    task_scene: TaskScene,
    rng: np.random.Generator,
    *,
    size: tuple[float, float] = (0.08, 0.08),
    margin: float = 0.02,
    n_points: int = 50,
) -> TaskScene | None:
    """The scene with a box standing where the straight line's hand path is halfway.

    The box stands on the table under the point of the straight-line hand path farthest from both
    ends (the middle of the motion), tall enough to reach ``0.05 .. 0.12`` m above the hand there,
    with a random yaw. Returns None when the box would touch the start or goal configuration (closer
    than ``margin``) or leave the straight line collision-free.

    Parameters
    ----------
    task_scene : TaskScene
    rng : numpy.random.Generator
    size : (float, float)
        Footprint of the barrier (metres).
    margin : float
        Clearance required of the start and goal with the barrier in place.
    n_points : int
        Points of the straight line checked.

    Returns
    -------
    TaskScene or None
    """
    if not isinstance(task_scene, TaskScene):
        raise InvalidParameterError(
            f"add_barrier needs a TaskScene; got {type(task_scene).__name__}."
        )
    arm, scene = task_scene.arm, task_scene.scene
    line = task_scene.straight_line(n_points)
    frames = link_frames(arm, line)[0]
    hand = frames[:, -1, :3, 3]
    # The point of the hand path farthest from both ends: the middle of the motion.
    far = np.minimum(
        np.linalg.norm(hand - hand[0], axis=1), np.linalg.norm(hand - hand[-1], axis=1)
    )
    mid = hand[int(np.argmax(far))]
    height = float(np.clip(mid[2] + rng.uniform(0.05, 0.12), 0.1, 0.6))
    jitter = rng.uniform(-0.02, 0.02, size=2)
    box = Box(
        np.array([mid[0] + jitter[0], mid[1] + jitter[1], height / 2]),
        np.array([size[0], size[1], height]),
        float(rng.uniform(-np.pi, np.pi)),
        name="barrier",
    )
    objects = (*scene.objects, box)
    new_scene = scene.with_objects(objects)
    ends = link_frames(arm, np.stack([task_scene.start, task_scene.goal]))[0]
    if scene_distances(new_scene, ends)[:, -1].min() < margin:
        return None
    if scene_distances(new_scene, frames)[:, -1].min() >= 0.0:
        return None  # the straight line still passes: no barrier
    return TaskScene(task_scene.task, new_scene, task_scene.start, task_scene.goal, margin)


def make_learning_scene(
    task: str,
    arm: str = "wam",
    *,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    n_obstacles: int = 2,
    barrier: bool | None = None,
    margin: float = 0.02,
    max_tries: int = 40,
) -> TaskScene:
    """A task scene in which the straight line and a collision-only planner fail the task.

    Parameters
    ----------
    task : {"approach_right", "approach_left", "move_can", "laptop"}
    arm : str
        ``"wam"`` or ``"panda"``.
    seed : int, optional
        Seed of a fresh generator (ignored when ``rng`` is given).
    rng : numpy.random.Generator, optional
    n_obstacles : int
        Random boxes besides the target, the laptop and the barrier.
    barrier : bool, optional
        Add a barrier across the straight line (default: for ``move_can`` only; the laptop task
        has the laptop on the direct route and the approach tasks start on the wrong side of the
        target, whose box blocks the line, so the straight line already fails there).
    margin : float
        Clearance of start and goal (metres).
    max_tries : int
        Scenes drawn before giving up.

    Returns
    -------
    TaskScene

    Raises
    ------
    ConvergenceError
        No scene with a barrier and a collision-free start and goal within ``max_tries``.
    """
    check_choice("make_learning_scene", "task", task, tuple(TASKS))
    check_param("make_learning_scene", "max_tries", max_tries, int, 1, None, closed="left")
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            "The 'rng' parameter of make_learning_scene must be a numpy.random.Generator or None. "
            f"Got {rng!r} instead."
        )
    gen = rng if rng is not None else np.random.default_rng(seed)
    want_barrier = (task == "move_can") if barrier is None else bool(barrier)
    arm_obj = get_arm(arm)
    for _ in range(max_tries):
        ts = make_task_scene(
            task, arm_obj, rng=gen, n_obstacles=n_obstacles, margin=margin, max_tries=max_tries
        )
        if not want_barrier:
            return ts
        out = add_barrier(ts, gen, margin=margin)
        if out is not None:
            return out
    raise ConvergenceError(
        f"make_learning_scene found no {task!r} scene with a barrier across the straight line in "
        f"{max_tries} tries; raise max_tries or pass barrier=False."
    )
