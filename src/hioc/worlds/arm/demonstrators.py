"""Experts with hidden preferences that stand in for paper 002's human demonstrators.

Paper 002 (Sec. 4.1) collected about 50 kinesthetic demonstrations a task from four users. Here each
task has simulated users (:data:`USERS`), each with preferences of its own that the learner never
sees: how much clearance it keeps from obstacles, how hard it tries to keep the tool upright, to stay
on the required side of the target and off the laptop, how smooth it moves, and which way it likes
to go around an obstacle (in front, behind or over it: different homotopy classes). A demonstration
is the minimiser of the user's own continuous trajectory cost,

    U(xi) = a_smooth * sum_t ||(q_{t+1} - q_t) / r||^2 (T - 1)           (velocity energy)
          + a_clear  * mean_t max(0, d_safe - d_t)^2 / d_safe^2           (obstacle clearance)
          + a_up     * mean_t (1 - cos angle(tool axis, down))           (upright tool)
          + a_side   * mean_t s_t^2 softplus(wrong-side offset / 3 cm)   (approach side)
          + a_elec   * mean_t inside(laptop footprint, above its top)    (electronics)
          + a_via    * ||hand(mid) - via||^2                              (the user's route)
          + a_limit  * sum max(0, joint outside its limits)^2,

over smooth trajectories ``q(s) = (1 - s) q_start + s q_goal + sum_k sin(k pi s) c_k`` (``K`` sine
modes per joint, the ends fixed), by scipy's L-BFGS-B with batched finite-difference gradients,
followed by a little smooth noise (the user's own hand). It uses the arm's kinematics and exact
sphere-box distances but none of hioc's histogram features, learners or trajectory optimisers, so
the learned model faces a real mismatch. :func:`collision_only_trajectory` is the same optimiser with
only smoothness, clearance and limits: the obstacle-avoiding planner baseline (CHOMP's role in
paper 002's Table 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from hioc._validation import check_choice, check_param
from hioc.data import Trajectory
from hioc.errors import InvalidParameterError
from hioc.worlds.arm.distance import scene_distances
from hioc.worlds.arm.features import DOWN
from hioc.worlds.arm.kinematics import link_frames
from hioc.worlds.arm.tasks import TaskScene

__all__ = [
    "USERS",
    "ArmDemonstration",
    "User",
    "collision_only_trajectory",
    "demonstrate",
    "demonstrate_from",
    "demonstration_draws",
    "expert_cost",
]


@dataclass(frozen=True)
class User:
    """One simulated demonstrator's hidden preferences (weights of its trajectory cost).

    Attributes
    ----------
    name : str
    d_safe : float
        Clearance (metres) it keeps from obstacles.
    smooth, clear, upright, side, electronics, via, limit : float
        Weights of the cost terms (see the module docstring).
    route : {"front", "behind", "over"}
        Which way it goes around the obstacle in its way (the barrier, the target or the laptop).
    noise : float
        Standard deviation (radians) of the smooth noise on its sine-mode coefficients.
    """

    name: str
    d_safe: float = 0.05
    smooth: float = 1.0
    clear: float = 30.0
    upright: float = 20.0
    side: float = 40.0
    electronics: float = 40.0
    via: float = 10.0
    limit: float = 100.0
    route: str = "front"
    noise: float = 0.02


USERS: tuple[User, ...] = (
    User("careful", d_safe=0.08, upright=40.0, route="over", noise=0.015),
    User("direct", d_safe=0.03, smooth=2.0, via=5.0, route="front", noise=0.02),
    User("wide", d_safe=0.06, route="behind", noise=0.02),
    User("casual", d_safe=0.04, upright=10.0, side=25.0, route="front", noise=0.035),
)
"""Four users, like paper 002's four demonstrators."""


@dataclass(frozen=True, eq=False)
class ArmDemonstration:
    """A demonstrated joint trajectory in its task scene.

    Attributes
    ----------
    task_scene : TaskScene
    q : array of float, shape (T, n)
        Joint configurations from the start to the goal, inside the joint limits.
    user : str
        Who demonstrated it.
    """

    task_scene: TaskScene
    q: np.ndarray
    user: str = ""

    def to_trajectory(self, duration: float = 1.0) -> Trajectory:
        """The same demonstration as a :class:`hioc.data.Trajectory` (evenly timed, its scene kept)."""
        times = np.linspace(0.0, duration, self.q.shape[0])
        return Trajectory(times, self.q, scene=self.task_scene, name=self.user or None)


def _basis(n_points: int, n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    s = np.linspace(0.0, 1.0, n_points)
    return s, np.sin(np.pi * np.arange(1, n_modes + 1)[None, :] * s[:, None])


def _obstacle(task_scene: TaskScene):
    """The box the user's route goes around: the barrier, else the laptop, else the target."""
    objects = task_scene.scene.objects
    for name in ("barrier", "laptop"):
        for box in objects:
            if box.name == name:
                return box
    return task_scene.scene.target_box


def _via_point(task_scene: TaskScene, route: str) -> np.ndarray:
    box = _obstacle(task_scene)
    c = box.center.copy()
    reach = 0.5 * float(np.hypot(box.size[0], box.size[1])) + 0.12
    if route == "front":
        return np.array([c[0] + reach, c[1], max(box.top, 0.15)])
    if route == "behind":
        return np.array([c[0] - reach, c[1], max(box.top, 0.15)])
    return np.array([c[0], c[1], box.top + 0.15])


def _trajectories(task_scene: TaskScene, coeffs: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Trajectories (B, T, n) of sine-mode coefficients (B, K, n)."""
    s = np.linspace(0.0, 1.0, basis.shape[0])[:, None]
    line = (1.0 - s) * task_scene.start + s * task_scene.goal
    return line[None] + np.einsum("tk,bkn->btn", basis, coeffs)


def expert_cost(task_scene: TaskScene, q: np.ndarray, user: User) -> np.ndarray:
    """The user's cost ``U`` (B,) of trajectories ``q`` (B, T, n) in ``task_scene``."""
    arm, scene, task = task_scene.arm, task_scene.scene, task_scene.task
    b, t, n = q.shape
    flat = q.reshape(b * t, n)
    frames = link_frames(arm, flat)[0]
    geo = scene_distances(scene, frames).reshape(b, t, -1)
    hand = frames[:, -1, :3, 3].reshape(b, t, 3)
    axis = (frames[:, -1, :3, :3] @ arm.tool_axis).reshape(b, t, 3)
    r = np.minimum(arm.upper - arm.lower, 2 * np.pi)
    vel = np.diff(q, axis=1) / r
    cost = user.smooth * (vel**2).sum(axis=(1, 2)) * (t - 1)
    gap = np.maximum(0.0, user.d_safe - geo[..., -1])
    cost = cost + user.clear * (gap**2).mean(axis=1) / user.d_safe**2
    if task.upright:
        cost = cost + user.upright * (1.0 - axis @ DOWN).mean(axis=1)
    s = np.linspace(0.0, 1.0, t)
    if task.side is not None:
        dy = hand[..., 1] - scene.target_box.center[1]
        wrong = dy if task.side == "right" else -dy  # positive on the wrong side
        cost = (
            cost + user.side * (s**2 * 0.03 * np.logaddexp(0.0, wrong / 0.03)).mean(axis=1) / 0.03
        )
    if task.avoid_electronics:
        for box in scene.objects:
            if box.electronic:
                local = (hand - box.center) @ box.rotation
                sig = lambda x: 1.0 / (1.0 + np.exp(-np.clip(x, -50, 50)))  # noqa: E731
                inside = (
                    sig((box.half[0] - np.abs(local[..., 0])) / 0.02)
                    * sig((box.half[1] - np.abs(local[..., 1])) / 0.02)
                    * sig((local[..., 2] - box.half[2]) / 0.02)
                )
                cost = cost + user.electronics * inside.mean(axis=1)
    if user.via > 0:
        via = _via_point(task_scene, user.route)
        cost = cost + user.via * np.sum((hand[:, t // 2] - via) ** 2, axis=1)
    out = np.maximum(0.0, q - arm.upper) + np.maximum(0.0, arm.lower - q)
    return cost + user.limit * (out**2).sum(axis=(1, 2))


def _optimise(
    task_scene: TaskScene, user: User, n_points: int, n_modes: int, max_iter: int, c0: np.ndarray
) -> np.ndarray:
    _, basis = _basis(n_points, n_modes)
    n = task_scene.arm.n_joints
    size = n_modes * n
    eps = 1e-5

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        # One batched call: the point and its `size` forward-difference neighbours.
        batch = np.repeat(x[None], size + 1, axis=0)
        batch[1:] += eps * np.eye(size)
        u = expert_cost(
            task_scene, _trajectories(task_scene, batch.reshape(-1, n_modes, n), basis), user
        )
        return float(u[0]), (u[1:] - u[0]) / eps

    res = minimize(fun, c0.ravel(), jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
    return res.x.reshape(n_modes, n)


def _finish(task_scene: TaskScene, coeffs: np.ndarray, n_points: int, n_modes: int) -> np.ndarray:
    _, basis = _basis(n_points, n_modes)
    q = _trajectories(task_scene, coeffs[None], basis)[0]
    arm = task_scene.arm
    q = np.clip(q, arm.lower, arm.upper)
    q[0], q[-1] = task_scene.start, task_scene.goal
    return q


def demonstrate(
    task_scene: TaskScene,
    user: User,
    rng: np.random.Generator,
    *,
    n_points: int = 30,
    n_modes: int = 4,
    max_iter: int = 80,
) -> ArmDemonstration:
    """One demonstration of ``user`` in ``task_scene``: its cost's minimiser plus its noise.

    Parameters
    ----------
    task_scene : TaskScene
    user : User
    rng : numpy.random.Generator
        Source of the noise and of the initial coefficients.
    n_points : int
        Points of the returned trajectory (start and goal included).
    n_modes : int
        Sine modes per joint of the trajectory family.
    max_iter : int
        L-BFGS-B iterations.

    Returns
    -------
    ArmDemonstration
        ``q`` (n_points, n), from ``task_scene.start`` to ``task_scene.goal``, inside the limits.
    """
    if not isinstance(task_scene, TaskScene):
        raise InvalidParameterError(
            f"demonstrate needs a TaskScene; got {type(task_scene).__name__}."
        )
    if not isinstance(user, User):
        raise InvalidParameterError(f"demonstrate needs a User (see USERS); got {user!r}.")
    check_choice("User", "route", user.route, ("front", "behind", "over"))
    check_param("demonstrate", "n_points", n_points, int, 3, None, closed="left")
    check_param("demonstrate", "n_modes", n_modes, int, 1, None, closed="left")
    check_param("demonstrate", "max_iter", max_iter, int, 1, None, closed="left")
    draws = demonstration_draws(task_scene, user, rng, n_modes=n_modes)
    return demonstrate_from(task_scene, user, draws, n_points=n_points, max_iter=max_iter)


def demonstration_draws(
    task_scene: TaskScene, user: User, rng: np.random.Generator, *, n_modes: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """All that :func:`demonstrate` draws from ``rng``, drawn in its order.

    A demonstration takes two fixed-size draws and nothing that depends on its optimisation:
    the initial sine coefficients and the user's noise on the optimum, both ``(n_modes, n)``. A
    caller can draw them here in turn and run :func:`demonstrate_from` elsewhere (another
    process): the demonstrations and ``rng`` afterwards are those of :func:`demonstrate` in turn.
    """
    n = task_scene.arm.n_joints
    c0 = rng.normal(0.0, 0.05, size=(n_modes, n))
    noise = rng.normal(0.0, user.noise, size=(n_modes, n))
    return c0, noise


def demonstrate_from(
    task_scene: TaskScene,
    user: User,
    draws: tuple[np.ndarray, np.ndarray],
    *,
    n_points: int = 30,
    max_iter: int = 80,
) -> ArmDemonstration:
    """:func:`demonstrate` with its random draws given (:func:`demonstration_draws`)."""
    c0, noise = (np.asarray(a, dtype=float) for a in draws)
    n_modes = c0.shape[0]
    if c0.shape != (n_modes, task_scene.arm.n_joints) or noise.shape != c0.shape:
        raise InvalidParameterError(
            f"demonstrate_from needs two (n_modes, {task_scene.arm.n_joints}) draws; got "
            f"{c0.shape} and {noise.shape} (use demonstration_draws)."
        )
    coeffs = _optimise(task_scene, user, n_points, n_modes, max_iter, c0)
    coeffs = coeffs + noise / np.arange(1, n_modes + 1)[:, None]
    return ArmDemonstration(task_scene, _finish(task_scene, coeffs, n_points, n_modes), user.name)


def collision_only_trajectory(
    task_scene: TaskScene,
    *,
    n_points: int = 30,
    n_modes: int = 4,
    max_iter: int = 80,
    d_safe: float = 0.05,
) -> np.ndarray:
    """The obstacle-avoiding planner baseline: smoothness, clearance and limits only.

    Starts from the straight line (zero coefficients) and minimises the velocity energy plus the
    clearance penalty (``d_safe`` metres), with no task preference at all.

    Returns
    -------
    array of float, shape (n_points, n)
    """
    if not isinstance(task_scene, TaskScene):
        raise InvalidParameterError(
            f"collision_only_trajectory needs a TaskScene; got {type(task_scene).__name__}."
        )
    user = User("collision-only", d_safe=d_safe, upright=0.0, side=0.0, electronics=0.0, via=0.0)
    n = task_scene.arm.n_joints
    # A tiny deterministic nudge so that a straight line through an obstacle's middle has a
    # direction to leave by.
    c0 = np.full((n_modes, n), 1e-3)
    coeffs = _optimise(task_scene, user, n_points, n_modes, max_iter, c0)
    return _finish(task_scene, coeffs, n_points, n_modes)
