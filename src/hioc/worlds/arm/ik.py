"""Inverse kinematics of a serial arm that prefers natural postures.

:func:`inverse_kinematics` solves for joint angles that put the end effector at a target position
(and optionally a tool axis or a full rotation) by damped least squares from several starts, and
among the solutions that reach the target picks the one with the lowest :func:`posture_cost`
(joints away from their limits, elbow up and towards the hand), the way people pose an arm.
Forward kinematics and Jacobians are in :mod:`hioc.worlds.arm.kinematics`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hioc._validation import as_float_array, check_param
from hioc.errors import ConvergenceError, InvalidParameterError
from hioc.worlds.arm.kinematics import (
    MAX_METRES,
    Arm,
    check_arm,
    check_configurations,
    check_finite_rows,
    jacobian,
    link_frames,
)

__all__ = ["IKResult", "inverse_kinematics", "posture_cost"]


@dataclass(frozen=True)
class IKResult:
    """Result of :func:`inverse_kinematics`.

    Attributes
    ----------
    q : array of float, shape (B, n)
        Best configuration found for every target (inside the joint limits).
    success : array of bool, shape (B,)
        Whether the position error is below ``tol`` and the axis error below ``axis_tol``.
    position_error : array of float, shape (B,)
        Distance from the end-effector to its target (metres).
    axis_error : array of float, shape (B,)
        Orientation error (radians): angle between the tool axis and its target direction, or the
        rotation angle between the end-effector frame and its target rotation; 0 if none asked.
    """

    q: np.ndarray
    success: np.ndarray
    position_error: np.ndarray
    axis_error: np.ndarray


def _orientation_error(
    rot: np.ndarray, axes: np.ndarray | None, rots: np.ndarray | None, arm: Arm
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-vector error (B, 3) towards the target and its angle (B,), for axis or full targets.

    For a tool-axis target ``a*`` the error is ``a x a*``; for a full rotation target ``R*`` it is
    ``(1/2) sum_i r_i x r*_i`` over the columns (Siciliano et al., Sec. 3.7.3). Both vanish at the
    target and point along the rotation that reduces the misalignment.
    """
    if rots is not None:
        err = 0.5 * np.sum(np.cross(rot.transpose(0, 2, 1), rots.transpose(0, 2, 1)), axis=1)
        rel = rots @ rot.transpose(0, 2, 1)
        cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
        vee = np.stack(
            [rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]],
            axis=1,
        )
        return err, np.arctan2(0.5 * np.linalg.norm(vee, axis=1), cos)
    cur = rot @ arm.tool_axis
    cross = np.cross(cur, axes)
    return cross, np.arctan2(np.linalg.norm(cross, axis=1), np.sum(cur * axes, axis=1))


def posture_cost(arm: Arm, q: object) -> np.ndarray:
    """How unnatural a configuration looks: near its joint limits, elbow down or behind.

    People pose an arm with the joints away from their limits and the elbow up and out, towards
    the hand rather than behind the shoulder. With the shoulder ``s`` (origin of link frame 1), the
    elbow ``e`` (origin of ``arm.elbow_frame``), the hand ``h`` and the upper-arm length
    ``L = |e - s|``, the cost is the sum of

    * the joint-limit term ``mean_j (2 (q_j - m_j) / (u_j - l_j))^2`` (0 at the middle ``m`` of
      every range, 1 at the limits),
    * the elbow-down term ``max(0, z_line - e_z) / L``, where ``z_line`` is the height of the
      shoulder-hand segment at the elbow's projection onto it (the "elbow up" IK branch costs 0),
    * the elbow-behind term ``max(0, -(e - s) . d) / L``, with ``d`` the horizontal unit vector
      from the shoulder towards the hand (0 when the hand is straight above or below the
      shoulder).

    Parameters
    ----------
    arm : Arm
    q : array_like, shape (n,) or (B, n)

    Returns
    -------
    array of float, shape (B,)
        0 for a natural pose; larger is less natural.
    """
    check_arm(arm, "posture_cost")
    qq = check_configurations(q, arm.n_joints, "q", arm.name)
    frames = link_frames(arm, qq)[0]
    half = 0.5 * (arm.upper - arm.lower)
    limits = np.mean(((qq - 0.5 * (arm.upper + arm.lower)) / half) ** 2, axis=1)
    s = frames[:, 0, :3, 3]
    e = frames[:, arm.elbow_frame - 1, :3, 3]
    h = frames[:, -1, :3, 3]
    length = np.maximum(np.linalg.norm(e - s, axis=1), 1e-9)
    reach = h - s
    t = np.clip(
        np.sum((e - s) * reach, axis=1) / np.maximum(np.sum(reach * reach, axis=1), 1e-18), 0, 1
    )
    down = np.maximum(0.0, s[:, 2] + t * reach[:, 2] - e[:, 2]) / length
    flat = reach[:, :2]
    norm = np.linalg.norm(flat, axis=1)
    d = np.where(norm[:, None] > 1e-9, flat / np.maximum(norm, 1e-9)[:, None], 0.0)
    behind = np.maximum(0.0, -np.sum((e - s)[:, :2] * d, axis=1)) / length
    return limits + down + behind


def inverse_kinematics(
    arm: Arm,
    positions: object,
    *,
    axes: object | None = None,
    rotations: object | None = None,
    q0: object | None = None,
    rng: np.random.Generator | None = None,
    n_restarts: int = 8,
    max_iter: int = 200,
    damping: float = 0.05,
    tol: float = 1e-4,
    axis_tol: float = 1e-3,
    max_step: float = 0.3,
    raise_on_failure: bool = False,
    prefer_natural: bool = False,
) -> IKResult:
    """Batched damped-least-squares IK for end-effector positions and, optionally, orientations.

    Each iteration solves ``dq = J^T (J J^T + lambda^2 I)^{-1} e`` (Wampler's damped least squares)
    for the stacked error ``e = [p* - p, e_R]``: position, then (when an orientation is asked) the
    rotation-vector error towards the target tool axis or full rotation, with the angular rows of
    the geometric Jacobian. The step is scaled to at most ``max_step`` radians and clipped into
    the joint limits. Targets not reached restart from uniformly random configurations.

    Parameters
    ----------
    arm : Arm
    positions : array_like, shape (3,) or (B, 3)
        World positions of the end-effector frame origin.
    axes : array_like, shape (3,) or (B, 3), optional
        World directions the arm's ``tool_axis`` should point along (normalised here); the
        rotation about that axis stays free.
    rotations : array_like, shape (3, 3) or (B, 3, 3), optional
        Full world orientations of the end-effector frame (instead of ``axes``).
    q0 : array_like, shape (n,) or (B, n), optional
        Initial guess; defaults to the middle of the joint limits.
    rng : numpy.random.Generator, optional
        Source of the restarts; ``numpy.random.default_rng(0)`` when omitted.
    n_restarts : int
        Random restarts for targets not yet reached.
    max_iter : int
        Iterations per attempt.
    damping : float
        ``lambda`` of the damped least squares (metres / radians).
    tol, axis_tol : float
        Convergence thresholds on position (metres) and orientation angle (radians).
    max_step : float
        Largest joint step per iteration (radians, infinity norm).
    raise_on_failure : bool
        Raise :class:`~hioc.errors.ConvergenceError` if any target is not reached.
    prefer_natural : bool
        Keep restarting after a target is reached (all ``n_restarts`` restarts run) and return,
        of the solutions that reach it, the one with the lowest :func:`posture_cost`: joints away
        from their limits, elbow up and towards the hand. False returns the first solution found.

    Returns
    -------
    IKResult
        ``axis_error`` holds the orientation error (axis angle or full rotation angle).
    """
    owner = "inverse_kinematics"
    check_arm(arm, owner)
    check_param(owner, "n_restarts", n_restarts, int, 0, None, closed="left")
    check_param(owner, "max_iter", max_iter, int, 1, None, closed="left")
    check_param(owner, "damping", damping, float, 0.0, 1e6)  # refuses inf (NaN steps) too
    check_param(owner, "tol", tol, float, 0.0, None)
    check_param(owner, "axis_tol", axis_tol, float, 0.0, None)
    check_param(owner, "max_step", max_step, float, 0.0, None)
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InvalidParameterError(
            f"The 'rng' parameter of {owner} must be a numpy.random.Generator or None. Got "
            f"{rng!r} instead; pass numpy.random.default_rng(seed)."
        )
    pos = as_float_array(positions, "positions", "(3,) or (B, 3)")
    pos = pos[None, :] if pos.ndim == 1 else pos
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise InvalidParameterError(
            f"positions must be an array of shape (3,) or (B, 3), one world point (metres) per "
            f"target; got shape {np.shape(positions)}."
        )
    check_finite_rows(pos, "positions", "target")
    if np.abs(pos).max() > MAX_METRES:
        raise InvalidParameterError(
            f"positions holds {float(np.abs(pos).max()):.3g}, beyond {MAX_METRES:g}; give target "
            "points in metres."
        )
    b = pos.shape[0]
    if axes is not None and rotations is not None:
        raise InvalidParameterError("Give at most one of axes and rotations to inverse_kinematics.")
    ax = rots = None
    if axes is not None:
        ax = as_float_array(axes, "axes", f"(3,) or ({b}, 3)")
        if ax.shape not in ((3,), (b, 3)):
            raise InvalidParameterError(
                f"axes must have shape (3,) or ({b}, 3); got shape {ax.shape}."
            )
        ax = np.broadcast_to(ax, (b, 3)).copy()
        check_finite_rows(ax, "axes", "target")
        norms = np.linalg.norm(ax, axis=1)
        if not np.all(np.isfinite(norms)) or np.any(norms < 1e-12):
            raise InvalidParameterError("axes must be finite, non-zero 3-vectors, one per target.")
        ax /= norms[:, None]
    if rotations is not None:
        rots = as_float_array(rotations, "rotations", f"(3, 3) or ({b}, 3, 3)")
        if rots.shape not in ((3, 3), (b, 3, 3)):
            raise InvalidParameterError(
                f"rotations must have shape (3, 3) or ({b}, 3, 3); got shape {rots.shape}."
            )
        rots = np.broadcast_to(rots, (b, 3, 3)).copy()
        gram = rots @ rots.transpose(0, 2, 1)
        if not np.all(np.isfinite(rots)) or not np.allclose(gram, np.eye(3), atol=1e-6):
            raise InvalidParameterError("rotations must be finite orthonormal 3x3 matrices.")
    oriented = ax is not None or rots is not None
    n = arm.n_joints
    mid = 0.5 * (arm.lower + arm.upper)
    if q0 is None:
        q = np.broadcast_to(mid, (b, n)).copy()
    else:
        guess = check_configurations(q0, n, "q0", arm.name)
        if guess.shape[0] not in (1, b):
            raise InvalidParameterError(
                f"q0 for arm {arm.name!r} must be one initial guess for every target or one per "
                f"target: ({n},) or ({b}, {n}); got shape {np.shape(q0)}."
            )
        q = np.broadcast_to(guess, (b, n)).copy()
    q = np.clip(q, arm.lower, arm.upper)
    rng = np.random.default_rng(0) if rng is None else rng
    best_q = q.copy()
    best_pe = np.full(b, np.inf)
    best_ae = np.full(b, np.inf)
    done = np.zeros(b, dtype=bool)
    m = 6 if oriented else 3
    eye = np.eye(m) * damping**2

    def errors(frames: np.ndarray, todo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dp = pos[todo] - frames[:, -1, :3, 3]
        if not oriented:
            return dp, np.linalg.norm(dp, axis=1), np.zeros(todo.size)
        er, angle = _orientation_error(
            frames[:, -1, :3, :3],
            None if ax is None else ax[todo],
            None if rots is None else rots[todo],
            arm,
        )
        return np.concatenate([dp, er], axis=1), np.linalg.norm(dp, axis=1), angle

    best_pc = np.full(b, np.inf)
    for attempt in range(n_restarts + 1):
        todo = np.arange(b) if prefer_natural else np.flatnonzero(~done)
        if todo.size == 0:
            break
        qa = q[todo] if attempt == 0 else rng.uniform(arm.lower, arm.upper, size=(todo.size, n))
        for _ in range(max_iter):
            jac, frames = jacobian(arm, qa)
            err, pe, ae = errors(frames, todo)
            if np.all((pe <= tol) & (ae <= axis_tol)):
                break
            jr = jac[:, :m]
            jjt = jr @ jr.transpose(0, 2, 1) + eye
            dq = (jr.transpose(0, 2, 1) @ np.linalg.solve(jjt, err[..., None]))[..., 0]
            scale = np.maximum(1.0, np.abs(dq).max(axis=1) / max_step)
            qa = np.clip(qa + dq / scale[:, None], arm.lower, arm.upper)
        _, pe, ae = errors(link_frames(arm, qa)[0], todo)
        better = (pe + ae) < (best_pe[todo] + best_ae[todo])
        if prefer_natural:
            reached = (pe <= tol) & (ae <= axis_tol)
            pc = np.where(reached, posture_cost(arm, qa), np.inf)
            better = np.where(done[todo], reached & (pc < best_pc[todo]), better | reached)
            best_pc[todo[better]] = pc[better]
        idx = todo[better]
        best_q[idx], best_pe[idx], best_ae[idx] = qa[better], pe[better], ae[better]
        done[todo] = (best_pe[todo] <= tol) & (best_ae[todo] <= axis_tol)
    if raise_on_failure and not np.all(done):
        k = int(np.flatnonzero(~done)[0])
        raise ConvergenceError(
            f"inverse kinematics of arm {arm.name!r} did not reach target {k} at {pos[k]} (best "
            f"position error {best_pe[k]:.3g} m, orientation error {best_ae[k]:.3g} rad) after "
            f"{n_restarts} restarts; the target may be out of reach: move it closer to the base, "
            "or raise n_restarts / max_iter."
        )
    return IKResult(q=best_q, success=done, position_error=best_pe, axis_error=best_ae)
