"""How closely the LQR layer's mean follows its graph path, and why (issue 16, docs/layered.md).

On one trial of a prepared :mod:`hioc.experiments.layered` folder: the trial's LQR layer
(:func:`~hioc.experiments.layered.fit_lqr_layer`, waypoints of each demonstration's own Eq. 3
projection), and on every scene the problem posed by that projection. Per scene, at the waypoint
times (joint space, radians, mean over the waypoints):

* ``demo``: the demonstration's distance to its waypoints (what ``Theta_w`` is fitted to);
* ``mean``: the LQR mean's distance to them; ``line``: the straight line's;
* ``penalty``: the waypoint cost of the mean, ``sum_k dev_k^T Theta_w dev_k`` (angles, velocities
  and accelerations against ``[w_k, 0, 0]``).

Then the same with ``Theta_w`` scaled by ``c`` (``Theta``, ``Theta_f`` kept) together with the
withheld demonstrations' mean log-density, the scenes grouped by their number of waypoints, and
LQR fits on synthetic waypoints: each training demonstration's own points at the assigned times
plus Gaussian noise of ``sigma`` rad per joint, which shows how the learned ``Theta_w`` follows the
demonstrations' distance to their waypoints.

Command (the folder of a ``hioc reproduce layered --folder DIR`` run with the same settings)::

    python -m hioc.experiments.layered_waypoints --folder DIR --task move_can --n-scenes 64 \\
        --n-nodes 20000 --k 15 --demo-iter 30
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.experiments.layered import Config, fit_lqr_layer, scene_data, trial_split
from hioc.lqr import (
    WaypointDemonstration,
    WaypointLQR,
    WaypointLQRParams,
    WaypointProblem,
    trajectory_distribution,
)
from hioc.worlds.arm.layered import lqr_demonstration, path_waypoints

__all__ = ["markdown", "noisy_waypoints", "scaled_waypoint_penalty", "study", "waypoint_gaps"]

SCALES = (0.0, 0.1, 1.0, 10.0, 100.0, 1000.0)
SIGMAS = (0.05, 0.2, 0.6)


def scaled_waypoint_penalty(params: WaypointLQRParams, c: float) -> WaypointLQRParams:
    """``params`` with ``Theta_w`` multiplied by ``c >= 0`` (``Theta`` and ``Theta_f`` kept)."""
    check_param("scaled_waypoint_penalty", "c", c, (int, float), 0.0, None, closed="left")
    return WaypointLQRParams(params.theta, params.theta_w * float(c), params.theta_f)


def waypoint_gaps(params: WaypointLQRParams, demo: WaypointDemonstration) -> dict[str, float]:
    """Distances at the waypoint times of ``demo.problem`` (see the module docstring)."""
    pr = demo.problem
    g = trajectory_distribution(params, pr)
    t, w, n = pr.times, pr.waypoints, pr.n_joints
    line = np.linspace(pr.start, pr.goal, pr.horizon + 1)
    d_w, _ = pr.deviations()
    dev = np.einsum("kij,kj->ki", d_w, g.state_mean[t])
    if t.size == 0:
        nan = float("nan")
        return {"k": 0, "demo": nan, "mean": nan, "line": nan, "penalty": 0.0,
                "mean_to_demo": float(np.linalg.norm(g.mean - demo.trajectory, axis=1).mean())}  # fmt: skip
    return {
        "k": int(t.size),
        "demo": float(np.linalg.norm(demo.trajectory[t] - w, axis=1).mean()),
        "mean": float(np.linalg.norm(g.mean[t] - w, axis=1).mean()),
        "line": float(np.linalg.norm(line[t] - w, axis=1).mean()),
        "penalty": float(np.einsum("ki,ij,kj->", dev, params.theta_w, dev)),
        "mean_to_demo": float(np.linalg.norm(g.mean - demo.trajectory, axis=1).mean()),
        "spread": float(np.sqrt(np.trace(g.state_cov[t][:, :n, :n], axis1=1, axis2=2)).mean()),
    }


def noisy_waypoints(
    demo: WaypointDemonstration, sigma: float, rng: np.random.Generator
) -> WaypointDemonstration:
    """``demo`` with waypoints at its own points (same times) plus N(0, sigma^2) in every joint."""
    check_param("noisy_waypoints", "sigma", sigma, (int, float), 0.0, None, closed="left")
    pr = demo.problem
    w = demo.trajectory[pr.times] + sigma * rng.standard_normal(pr.waypoints.shape)
    return WaypointDemonstration(
        WaypointProblem(pr.start, pr.goal, w, pr.times, pr.horizon, pr.dt), demo.trajectory
    )


def _mean(rows: Sequence[dict[str, float]], key: str) -> float:
    vals = [r[key] for r in rows if r["k"] > 0]
    return float(np.mean(vals)) if vals else float("nan")


def _eig(m: np.ndarray, n: int) -> list[float]:
    return np.linalg.eigvalsh(m[:n, :n]).tolist()


def study(
    config: Config,
    task: str,
    *,
    trial: int = 0,
    scales: Sequence[float] = SCALES,
    sigmas: Sequence[float] = SIGMAS,
    seed: int = 7,
) -> dict[str, Any]:
    """The measurements of the module docstring on ``config.folder`` (built there if absent)."""
    clock = time.process_time()
    config = replace(config, tasks=task, lqr_paths="projection")
    scenes, demos, graphs = scene_data(task, config, Path(config.folder))
    train, test = trial_split(config, task, len(scenes), trial)
    lqr = fit_lqr_layer(config, train, scenes, demos, graphs, None)
    params, n = lqr.params_, lqr.n_joints_
    data = [
        lqr_demonstration(ts, d.q, path_waypoints(g.positions(), g.paths[0]), horizon=config.horizon,
                          dt=config.dt)
        for ts, d, g in zip(scenes, demos, graphs, strict=True)
    ]  # fmt: skip
    rows = [waypoint_gaps(params, d) for d in data]
    out: dict[str, Any] = {
        "task": task, "trial": trial, "n_train": len(train), "n_test": len(test),
        "n_nodes": config.n_nodes, "k": config.k,
        "fit": {"n_iter": lqr.n_iter_, "converged": lqr.converged_,
                "moment_residual": lqr.moment_residual_},
        "theta_w_angle_eigenvalues": _eig(params.theta_w, n),
        "theta_f_angle_eigenvalues": _eig(params.theta_f, n),
        "sets": {name: {k: _mean([rows[i] for i in idx], k)
                        for k in ("demo", "mean", "line", "penalty", "mean_to_demo", "spread")}
                 for name, idx in (("train", train), ("test", test))},
    }  # fmt: skip
    out["scaled"] = []
    for c in scales:
        p_c = scaled_waypoint_penalty(params, c)
        r_c = [waypoint_gaps(p_c, data[i]) for i in test]
        logp = [trajectory_distribution(p_c, data[i].problem).log_prob(data[i].trajectory)
                for i in test]  # fmt: skip
        out["scaled"].append({"c": float(c), "mean": _mean(r_c, "mean"), "line": _mean(r_c, "line"),
                              "penalty": _mean(r_c, "penalty"),
                              "mean_to_demo": _mean(r_c, "mean_to_demo"),
                              "test_log_density": float(np.mean(logp))})  # fmt: skip
    out["by_waypoints"] = [
        {"k": k, "scenes": sum(r["k"] == k for r in rows),
         **{key: float(np.mean([r[key] for r in rows if r["k"] == k]))
            for key in ("demo", "mean", "line")}}
        for k in sorted({r["k"] for r in rows if r["k"] > 0})
    ]  # fmt: skip
    rng = np.random.default_rng(seed)
    out["synthetic"] = []
    for sigma in sigmas:
        syn = [noisy_waypoints(d, sigma, rng) for d in data]
        m = WaypointLQR(max_iter=config.lqr_max_iter, l2=config.lqr_l2, progress=False)
        m.fit([syn[i] for i in train])
        r_s = [waypoint_gaps(m.params_, syn[i]) for i in test]
        out["synthetic"].append({"sigma": float(sigma), "n_iter": m.n_iter_,
                                 "theta_w_angle_eigenvalues": _eig(m.params_.theta_w, n),
                                 "demo": _mean(r_s, "demo"), "mean": _mean(r_s, "mean"),
                                 "mean_to_demo": _mean(r_s, "mean_to_demo")})  # fmt: skip
    out["cpu_s"] = time.process_time() - clock
    return out


def markdown(s: dict[str, Any]) -> str:
    """The study as markdown tables."""
    ev = np.asarray(s["theta_w_angle_eigenvalues"])
    lines = [
        f"{s['task']}, trial {s['trial']} ({s['n_train']} train / {s['n_test']} withheld scenes), "
        f"roadmaps of {s['n_nodes']} nodes (k = {s['k']}); LQR fit: n_iter {s['fit']['n_iter']}, "
        f"converged {s['fit']['converged']}, moment_residual {s['fit']['moment_residual']:.3g}; "
        f"{s['cpu_s']:.0f} CPU s.",
        "",
        "Theta_w, angle block: eigenvalues " + ", ".join(f"{e:.3g}" for e in ev) + " rad^-2; the "
        "standard deviation a waypoint's pull alone would allow, 1/sqrt(2 lambda): "
        + ", ".join(f"{x:.2f}" for x in 1 / np.sqrt(2 * np.maximum(ev, 1e-300)))
        + " rad.",
        "",
        "| scenes | demonstration to its waypoints | LQR mean to them | straight line to them | "
        "LQR spread at them (sqrt tr Cov) | LQR mean to the demonstration (all points) |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in s["sets"].items():
        lines.append(f"| {name} | {r['demo']:.3f} | {r['mean']:.3f} | {r['line']:.3f} | "
                     f"{r['spread']:.3f} | {r['mean_to_demo']:.3f} |")  # fmt: skip
    lines += ["", "Theta_w scaled by c, withheld scenes:", "",
              "| c | LQR mean to the waypoints | waypoint cost of the mean | LQR mean to the "
              "demonstration | withheld demonstrations' mean log-density |", "|---|---|---|---|---|"]  # fmt: skip
    for r in s["scaled"]:
        lines.append(f"| {r['c']:g} | {r['mean']:.3f} | {r['penalty']:.3g} | {r['mean_to_demo']:.3f} "
                     f"| {r['test_log_density']:.1f} |")  # fmt: skip
    lines += ["", "By number of waypoints (all scenes, learned Theta_w):", "",
              "| waypoints | scenes | demonstration to them | LQR mean | straight line |",
              "|---|---|---|---|---|"]  # fmt: skip
    for r in s["by_waypoints"]:
        lines.append(f"| {r['k']} | {r['scenes']} | {r['demo']:.3f} | {r['mean']:.3f} | "
                     f"{r['line']:.3f} |")  # fmt: skip
    lines += ["", "Fits on synthetic waypoints (the demonstration's own points + N(0, sigma^2)), "
              "withheld scenes:", "",
              "| sigma (rad) | 1/(2 sigma^2) | Theta_w angle eigenvalues (median) | demonstration "
              "to its waypoints | LQR mean to them | LQR mean to the demonstration | L-BFGS "
              "iterations |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in s["synthetic"]:
        lines.append(f"| {r['sigma']:g} | {1 / (2 * r['sigma'] ** 2):.3g} | "
                     f"{np.median(r['theta_w_angle_eigenvalues']):.3g} | {r['demo']:.3f} | "
                     f"{r['mean']:.3f} | {r['mean_to_demo']:.3f} | {r['n_iter']} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--folder", required=True)
    ap.add_argument("--task", default="move_can")
    ap.add_argument("--trial", type=int, default=0)
    for name in ("n_scenes", "n_nodes", "k", "demo_iter", "seed", "horizon"):
        ap.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(Config, name))
    ap.add_argument("--lqr-l2", type=float, default=Config.lqr_l2)
    a = ap.parse_args(argv)
    config = Config(tasks=a.task, n_scenes=a.n_scenes, n_nodes=a.n_nodes, k=a.k,
                    demo_iter=a.demo_iter, seed=a.seed, horizon=a.horizon, lqr_l2=a.lqr_l2,
                    folder=a.folder)  # fmt: skip
    print(markdown(study(config, a.task, trial=a.trial)))


if __name__ == "__main__":
    main()
