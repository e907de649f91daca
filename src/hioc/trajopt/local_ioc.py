"""Locally-optimal IOC (paper 002, Sec. 4.3): learn ``theta`` by matching LTO outputs' features.

The graph-free alternative the paper tried and found to fail: instead of the MaxEnt distribution
over a graph's paths, the "prediction" under the current weights is the output of the local
trajectory optimiser (:func:`hioc.trajopt.lto`) started from the straight line, or from several
random smooth starts with their features averaged (the paper's two versions), and ``theta`` moves
to make the demonstrations' features cheaper than the predictions' (an MMP-like setting, Ratliff et
al. 2009, without loss augmentation):

    L(theta) = mean_s [ theta^T F(demo_s) - theta^T Fbar_s(theta) ] + (l2 / 2) ||theta||^2,
    g        = mean_s [ F(demo_s) - Fbar_s(theta) ] + l2 theta,
    theta   <- max(0, theta - rate / sqrt(k + 1) * g),

with ``F(q)`` the mean one-hot feature vector of a trajectory's points (so demonstrations and
predictions of different lengths compare) and ``Fbar_s`` the mean of ``F`` over the LTO outputs of
scene ``s``. ``g`` is a subgradient of ``L`` only where LTO returns the global minimiser; LTO's
output is a local one and jumps between basins as ``theta`` changes, which is why the iteration
need not settle. Weights stay non-negative like the graph learner's (a constant added to a
histogram group changes nothing, so the bound restricts no cost shape). The feature-matching gap
``||mean_s (F(demo_s) - Fbar_s)||_1`` is the quantity that goes to zero when the learned cost
reproduces the demonstrations' statistics; :attr:`LocalIOCResult.history` keeps it, ``L`` and the
weights' change at every iteration for the loss-curve figure of ``hioc reproduce manipulation``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hioc._progress import progress_bar
from hioc._validation import check_choice, check_param
from hioc.errors import InvalidParameterError
from hioc.parallel import map_in_order
from hioc.trajopt.core import DEFAULT_DURATION, smooth_perturbations, straight_line
from hioc.trajopt.learned import LTO_PARAMETERS, LearnedCost, lto
from hioc.worlds.arm.features import DEFAULT_GROUPS
from hioc.worlds.arm.tasks import TaskScene

__all__ = ["LocalIOCResult", "locally_optimal_ioc", "mean_features"]


def mean_features(task_scene: TaskScene, q: np.ndarray) -> np.ndarray:
    """Mean one-hot feature vector (D,) over the points of a joint trajectory q (T, dof)."""
    feats = task_scene.features(np.asarray(q, dtype=float), groups=DEFAULT_GROUPS)
    counts = np.bincount(feats.columns.ravel(), minlength=feats.n_features)
    return counts / feats.n_nodes


@dataclass(frozen=True)
class LocalIOCResult:
    """What :func:`locally_optimal_ioc` returns.

    Attributes
    ----------
    weights : array of float, shape (D,)
        The last iterate.
    history : dict of str to list of float
        Per iteration (the starting weights first): ``loss`` (L above), ``gap`` (the L1
        feature-matching gap), ``step`` (L2 norm of the weight change that followed, NaN last).
    converged : bool
        Whether the relative weight change fell below ``tol`` before ``max_iter``.
    n_iter : int
    starts : str
        ``"line"`` or ``"random"``.
    """

    weights: np.ndarray
    history: dict[str, list[float]]
    converged: bool
    n_iter: int
    starts: str


def _starts(ts: TaskScene, n_waypoints: int, n_random: int, rng: np.random.Generator) -> np.ndarray:
    line = straight_line(ts.start, ts.goal, n_waypoints)
    if n_random == 0:
        return line
    arm = ts.arm
    rand = smooth_perturbations(
        ts.start, ts.goal, n_waypoints, n_random, rng=rng, lower=arm.lower, upper=arm.upper
    )
    return np.concatenate([line, rand])


def _lto_features(
    ts: TaskScene, theta: np.ndarray, x0: np.ndarray, parameters: str, lto_iterations: int,
    duration: float,
) -> np.ndarray:  # fmt: skip
    """Mean features of LTO's refined trajectories from the starts ``x0`` in one scene."""
    cost = LearnedCost(ts.scene, theta, ts.start, upright=ts.upright)
    out = lto(cost, x0, ts.goal, parameters=parameters, n_iterations=lto_iterations,
              duration=duration)  # fmt: skip
    return np.mean([mean_features(ts, q) for q in out.refined.full()], axis=0)


def locally_optimal_ioc(
    task_scenes: Sequence[TaskScene],
    demonstrations: Sequence[np.ndarray],
    *,
    init: np.ndarray,
    starts: str = "line",
    n_random: int = 4,
    parameters: str = "constrained",
    lto_iterations: int = 100,
    n_waypoints: int = 48,
    duration: float = DEFAULT_DURATION,
    rate: float = 1.0,
    l2: float = 0.1,
    max_iter: int = 30,
    tol: float = 1e-3,
    seed: int = 0,
    progress: bool = False,
    executor: Any = None,
) -> LocalIOCResult:
    """Projected subgradient descent on the feature-matching loss of LTO outputs (module docstring).

    Parameters
    ----------
    task_scenes : sequence of TaskScene
        Training scenes.
    demonstrations : sequence of array, shape (T_s, dof)
        One demonstrated joint trajectory per scene, from its start to its goal.
    init : array of float, shape (D,)
        Starting weights (the paper: random; or the graph-learned weights, to refine them).
    starts : {"line", "random"}
        LTO from the straight line alone, or from the straight line and ``n_random`` random
        smooth perturbations of it (fixed per scene for the whole run), features averaged.
    parameters : {"constrained", "aggressive"}
        LTO's parameter set (:data:`hioc.trajopt.LTO_PARAMETERS`).
    lto_iterations, n_waypoints, duration
        LTO's settings (paper 002: 100 iterations).
    rate : float
        Step ``rate / sqrt(k + 1)`` at iteration ``k``.
    l2 : float
        L2 regularisation.
    max_iter : int
        IOC iterations (each runs LTO on every training scene).
    tol : float
        Stop when ``||theta_new - theta|| <= tol * max(1, ||theta||)``.
    seed : int
        Seed of the random starts.
    executor : concurrent.futures.Executor, optional
        Runs each iteration's LTO one task a scene (:func:`hioc.parallel.map_in_order`); the
        same result as without it.

    Returns
    -------
    LocalIOCResult
    """
    check_choice("locally_optimal_ioc", "starts", starts, ("line", "random"))
    check_choice("locally_optimal_ioc", "parameters", parameters, tuple(LTO_PARAMETERS))
    check_param("locally_optimal_ioc", "n_random", n_random, int, 1, None, closed="left")
    check_param("locally_optimal_ioc", "max_iter", max_iter, int, 1, None, closed="left")
    check_param("locally_optimal_ioc", "rate", rate, float, 0.0, None)
    check_param("locally_optimal_ioc", "l2", l2, float, 0.0, None, closed="left")
    check_param("locally_optimal_ioc", "tol", tol, float, 0.0, None, closed="left")
    scenes, demos = list(task_scenes), list(demonstrations)
    if not scenes or len(scenes) != len(demos):
        raise InvalidParameterError(
            f"locally_optimal_ioc needs one demonstration per training scene and at least one "
            f"scene; got {len(scenes)} scenes and {len(demos)} demonstrations."
        )
    if not all(isinstance(ts, TaskScene) for ts in scenes):
        raise InvalidParameterError("locally_optimal_ioc needs TaskScene training scenes.")
    d = sum(g.n_bins for g in DEFAULT_GROUPS)
    theta = np.asarray(init, dtype=float).copy()
    if theta.shape != (d,) or not np.all(np.isfinite(theta)) or np.any(theta < 0):
        raise InvalidParameterError(
            f"init must be {d} finite non-negative weights; got shape {np.shape(init)}."
        )
    rng = np.random.default_rng(seed)
    f_demo = np.stack([mean_features(ts, q) for ts, q in zip(scenes, demos, strict=True)])
    x0 = [_starts(ts, n_waypoints, 0 if starts == "line" else n_random, rng) for ts in scenes]
    history: dict[str, list[float]] = {"loss": [], "gap": [], "step": []}
    converged = False
    with progress_bar(total=max_iter, desc=f"local IOC ({starts})", enabled=progress) as bar:
        for k in range(max_iter + 1):
            calls = [(ts, theta, x0[s], parameters, lto_iterations, duration)
                     for s, ts in enumerate(scenes)]  # fmt: skip
            f_pred = np.stack(map_in_order(_lto_features, calls, executor))
            diff = (f_demo - f_pred).mean(axis=0)
            history["loss"].append(float(theta @ diff + 0.5 * l2 * theta @ theta))
            history["gap"].append(float(np.abs(diff).sum()))
            if k == max_iter or converged:
                history["step"].append(float("nan"))
                break
            new = np.maximum(0.0, theta - rate / np.sqrt(k + 1.0) * (diff + l2 * theta))
            change = float(np.linalg.norm(new - theta))
            history["step"].append(change)
            converged = change <= tol * max(1.0, float(np.linalg.norm(new)))
            theta = new
            bar.update(1)
    n_updates = sum(1 for v in history["step"] if np.isfinite(v))
    return LocalIOCResult(theta, history, converged, n_updates, starts)
