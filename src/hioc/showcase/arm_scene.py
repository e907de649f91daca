"""A 7-DOF arm (WAM or Panda) in a random task scene, with a start-to-goal trajectory, in 3-D.

``hioc show arm-scene`` draws one seeded scene of a task of paper 002 (table, random boxes, the
target, the laptop for the laptop task), the arm's sphere model at its IK-placed start and goal, and
the hand's path along the joint-space straight line between them, coloured where that path is in
collision or above electronics. It reports the path's Table 1 metrics (papers 002 and 001) beside
the human demonstrations' numbers of paper 002, to show what the metrics measure: the straight line
is the naive baseline that the learned cost functions of the later experiments must beat.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hioc._validation import check_choice, check_param
from hioc.errors import InvalidParameterError
from hioc.runs.protocol import RunResult, markdown_table
from hioc.worlds.arm.distance import scene_distances
from hioc.worlds.arm.kinematics import forward_kinematics, sphere_centers
from hioc.worlds.arm.robots import ARMS
from hioc.worlds.arm.tasks import (
    TASKS,
    TaskScene,
    TrajectoryMetrics,
    evaluate_trajectory,
    make_task_scene,
)

__all__ = ["ArmSceneResult", "Config", "run"]

# Paper 002, Table 1, "Human" row: the demonstrations' own metrics on held-out scenes.
PAPER_HUMAN = {
    "approach_right": {"in_collision_pct": 0.5, "wrong_side_pct": 33.0},
    "approach_left": {"in_collision_pct": 0.5, "wrong_side_pct": 33.0},
    "move_can": {"in_collision_pct": 1.9, "normal_deviation_deg": 9.4},
    "laptop": {"in_collision_pct": 2.7, "normal_deviation_deg": 7.4, "above_electronics_pct": 2.1},
}


@dataclass(frozen=True)
class Config:
    """Settings of the arm-scene picture.

    Attributes
    ----------
    seed : int
        Seed of the scene (objects, start and goal).
    task : str
        One of ``approach_right``, ``approach_left``, ``move_can``, ``laptop``.
    arm : str
        ``wam`` or ``panda``.
    n_points : int
        Points of the start-to-goal trajectory.
    n_obstacles : int or None
        Random boxes besides the target (and laptop); random in 2..5 when None.
    n_poses : int
        Arm poses drawn along the trajectory (start and goal included).
    """

    seed: int = 0
    task: str = "laptop"
    arm: str = "wam"
    n_points: int = 60
    n_obstacles: int | None = None
    n_poses: int = 3

    @classmethod
    def quick(cls) -> Config:
        """A small, fast variant for CI."""
        return cls(n_points=15, n_poses=2)


@dataclass
class ArmSceneResult(RunResult):
    """The scene, the trajectory and its metrics."""

    config: Config
    task_scene: TaskScene
    trajectory: np.ndarray  # (T, n)
    metrics: TrajectoryMetrics
    in_collision: np.ndarray  # (T,) bool
    above_electronics: np.ndarray  # (T,) bool
    hand_path: np.ndarray = field(repr=False)  # (T, 3)

    def to_dict(self) -> dict[str, Any]:
        ts = self.task_scene
        return {
            "config": asdict(self.config),
            "task": ts.task.name,
            "arm": ts.arm.name,
            "start": ts.start,
            "goal": ts.goal,
            "objects": [
                {
                    "name": o.name,
                    "center": o.center,
                    "size": o.size,
                    "yaw": o.yaw,
                    "electronic": o.electronic,
                }
                for o in ts.scene.objects
            ],
            "target": ts.scene.target,
            "metrics": self.metrics.to_dict(),
            "paper_002_human": PAPER_HUMAN[ts.task.name],
            "trajectory": self.trajectory,
        }

    def to_markdown(self) -> str:
        ts, m = self.task_scene, self.metrics
        human = PAPER_HUMAN[ts.task.name]
        rows = []
        for key, label in (
            ("in_collision_pct", "points in collision (%)"),
            ("wrong_side_pct", "points on the wrong side of the target (%)"),
            ("normal_deviation_deg", "mean deviation of the hand normal from vertical (deg)"),
            ("above_electronics_pct", "points above electronics (%)"),
        ):
            value = getattr(m, key)
            if np.isnan(value):
                continue
            rows.append([label, float(value), human.get(key, "-")])
        table = markdown_table(
            ["metric (paper 002, Table 1)", "straight line (ours)", "human demos (paper)"], rows
        )
        verdict = markdown_table(
            ["criterion (paper 001, Table 1)", "straight line"],
            [
                ["collision-free", m.collision_free],
                ["completes task", m.completes_task],
                ["overall success", m.success],
            ],
        )
        return (
            f"# Arm scene: {ts.task.description.lower()} "
            f"({ts.arm.name}, seed {self.config.seed})\n\n"
            f"{len(ts.scene.objects)} objects on the table; the trajectory is the joint-space "
            f"straight line from start to goal ({len(self.trajectory)} points), the naive baseline "
            "that a learned cost must improve on. The paper's numbers are its human demonstrations "
            "on its own scenes, shown for scale, not as a like-for-like comparison.\n\n"
            f"{table}\n\n{verdict}\n\n![arm scene](arm_scene.png)\n"
        )

    def figures(self, out_dir: Path) -> list[Path]:
        return [_draw(self, Path(out_dir) / "arm_scene.png")]


def run(config: Config | None = None, *, progress: bool = True) -> ArmSceneResult:
    """Build the scene, the straight-line trajectory and its metrics.

    Parameters
    ----------
    config : Config, optional
        Defaults to ``Config()``.
    progress : bool
        Unused (the showcase takes about a second); kept for the common protocol.

    Returns
    -------
    ArmSceneResult
    """
    config = Config() if config is None else config
    if not isinstance(config, Config):
        raise InvalidParameterError(
            "The 'config' parameter of arm-scene must be an arm_scene.Config or None. Got "
            f"{config!r} instead; pass arm_scene.Config() or arm_scene.Config.quick()."
        )
    check_param("arm-scene", "seed", config.seed, int, 0, None, closed="left")
    check_choice("arm-scene", "task", config.task, tuple(TASKS))
    check_choice("arm-scene", "arm", config.arm, tuple(ARMS))
    check_param("arm-scene", "n_points", config.n_points, int, 2, None, closed="left")
    check_param("arm-scene", "n_poses", config.n_poses, int, 1, None, closed="left")
    ts = make_task_scene(config.task, config.arm, seed=config.seed, n_obstacles=config.n_obstacles)
    traj = ts.straight_line(config.n_points)
    frames = forward_kinematics(ts.arm, traj)
    geo = scene_distances(ts.scene, frames)
    return ArmSceneResult(
        config=config,
        task_scene=ts,
        trajectory=traj,
        metrics=evaluate_trajectory(ts, traj),
        in_collision=geo[:, -1] < 0,
        above_electronics=geo[:, 5] > 0.5,
        hand_path=frames[:, -1, :3, 3],
    )


# ------------------------------------------------------------------------------------------ drawing


def _box_faces(corners: np.ndarray) -> list[np.ndarray]:
    """The six faces of a box from its corners in ``Box.corners`` order (x, then y, then z sign)."""
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [corners[list(f)] for f in idx]


def _draw(result: ArmSceneResult, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ts = result.task_scene
    arm, scene = ts.arm, ts.scene
    fig = plt.figure(figsize=(13, 6.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)

    def colour(i: int) -> str:
        obj = scene.objects[i]
        if obj.electronic:
            return "#3b6fb6"
        return "#e0a030" if i == scene.target else "#9a9a9a"

    table = scene.table
    ax.add_collection3d(
        Poly3DCollection(_box_faces(table.corners()), facecolor="#c8b79a", alpha=0.25, lw=0.3)
    )
    for i, obj in enumerate(scene.objects):
        ax.add_collection3d(
            Poly3DCollection(
                _box_faces(obj.corners()), facecolor=colour(i), edgecolor="k", alpha=0.7, lw=0.4
            )
        )
        foot = obj.corners()[[0, 2, 6, 4], :2]
        top.add_patch(Polygon(foot, closed=True, facecolor=colour(i), edgecolor="k", alpha=0.8))
        top.annotate(obj.name, obj.center[:2], ha="center", va="center", fontsize=7)

    n_traj = len(result.trajectory)
    pose_idx = np.unique(
        np.linspace(0, n_traj - 1, max(result.config.n_poses, 2)).round().astype(int)
    )
    u, v = np.mgrid[0 : 2 * np.pi : 10j, 0 : np.pi : 6j]
    unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    frames = forward_kinematics(arm, result.trajectory[pose_idx])
    centers = sphere_centers(arm, frames)
    for k, idx in enumerate(pose_idx):
        last = idx == pose_idx[-1]
        alpha = 0.55 if last else 0.18
        tint = "#4a7a4a" if last else "#7a4a7a"
        for c, r in zip(centers[k], arm.sphere_radii, strict=True):
            xyz = c + r * unit
            ax.plot_surface(
                *xyz.transpose(2, 0, 1), color=tint, alpha=alpha, linewidth=0, shade=True
            )
        chain = np.concatenate([arm.base[None, :3, 3], frames[k, :, :3, 3]])
        ax.plot(*chain.T, color="k", lw=1.2, alpha=0.8)
        top.plot(*chain[:, :2].T, color=tint, lw=3, alpha=0.6)

    hand = result.hand_path
    bad = result.in_collision | result.above_electronics
    ax.plot(*hand.T, color="#d02020", lw=1.0)
    ax.scatter(*hand[~bad].T, s=8, color="#208020", depthshade=False, label="hand path")
    if result.above_electronics.any():
        pts = hand[result.above_electronics]
        ax.scatter(*pts.T, s=14, color="#1f4fff", depthshade=False, label="above electronics")
        top.scatter(*pts[:, :2].T, s=14, color="#1f4fff", zorder=3)
    if result.in_collision.any():
        pts = hand[result.in_collision]
        ax.scatter(
            *pts.T, s=14, color="#ff2020", marker="x", depthshade=False, label="in collision"
        )
        top.scatter(*pts[:, :2].T, s=14, color="#ff2020", marker="x", zorder=3)
    top.plot(*hand[:, :2].T, color="#d02020", lw=1.0, zorder=2)
    top.scatter(*hand[~bad, :2].T, s=8, color="#208020", zorder=3)
    top.plot(*hand[0, :2], "o", color="#7a4a7a", ms=8, label="start")
    top.plot(*hand[-1, :2], "s", color="#4a7a4a", ms=8, label="goal")

    lo = np.minimum(table.corners().min(axis=0), hand.min(axis=0)) - 0.05
    hi = np.maximum(table.corners().max(axis=0), centers.reshape(-1, 3).max(axis=0)) + 0.05
    lo[:2] = np.minimum(lo[:2], -0.3)
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=22, azim=-125)
    ax.legend(loc="upper left", fontsize=8)
    m = result.metrics
    ax.set_title(
        f"{arm.name}: {ts.task.description.lower()}\n"
        f"straight line: {m.in_collision_pct:.0f}% in collision, "
        f"{m.above_electronics_pct:.0f}% above electronics, "
        f"normal deviation {m.normal_deviation_deg:.1f} deg",
        fontsize=10,
    )
    tc = table.corners()
    top.set(xlim=(min(tc[:, 0].min(), -0.2), tc[:, 0].max()), ylim=(tc[:, 1].min(), tc[:, 1].max()))
    top.set_aspect("equal")
    top.plot(0, 0, "k^", ms=9, label="robot base")
    top.set_xlabel("x (m), away from the robot")
    top.set_ylabel("y (m), robot's left")
    top.set_title("top view (target orange, laptop blue)", fontsize=10)
    top.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
