"""A 7-DOF arm (WAM or Panda) in a random task scene, with a start-to-goal trajectory, in 3-D.

``hioc show arm-scene`` draws one seeded scene of a task of paper 002 (table, random boxes, the
target, the laptop for the laptop task), the arm's sphere model at its IK-placed start and goal, and
the hand's path along the joint-space straight line between them, coloured where that path is in
collision or above electronics. It reports the path's Table 1 metrics (papers 002 and 001) beside
the human demonstrations' numbers of paper 002, to show what the metrics measure: the straight line
is the naive baseline that the learned cost functions of the later experiments must beat.
"""

from __future__ import annotations

import textwrap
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
            f"{table}\n\n{verdict}\n\n{approach_note(ts, m)}![arm scene](arm_scene.png)\n"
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


def approach_note(ts: TaskScene, m: TrajectoryMetrics) -> str:
    """For approach tasks: which points the two side numbers count (a paragraph, or "")."""
    if ts.task.side is None:
        return ""
    return (
        f"The wrong-side percentage ({m.wrong_side_pct:.1f}%) counts every point of the path; "
        f"'completes task' looks only at the last 25% of the points, as paper 001 defines it "
        f"({100 * m.final_correct_side:.0f}% of them are on the {ts.task.side} side, at least 75% "
        "must be), so a path can start on the wrong side and still complete the task.\n\n"
    )


START, MID, GOAL = "#8a3f9a", "#a0a0a0", "#2f8a2f"
TARGET, ELECTRONIC, BOX, TABLE = "#e0a030", "#3b6fb6", "#9a9a9a", "#c8b79a"
# What the carry tasks carry (radius, height in metres), drawn at the tool point.
CARRIED = {"move_can": ("can", 0.033, 0.12), "laptop": ("cup", 0.04, 0.095)}


def _cylinder(centre: np.ndarray, axis: np.ndarray, radius: float, height: float) -> np.ndarray:
    """Surface points (3, 12, 2) of a cylinder around ``axis`` through ``centre``."""
    axis = axis / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, ref)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    ang = np.linspace(0, 2 * np.pi, 12)[:, None]
    h = np.array([-0.5, 0.5])[None, :] * height
    ring = radius * (np.cos(ang)[..., None] * u + np.sin(ang)[..., None] * v)  # (12, 1, 3)
    pts = centre + ring + h[..., None] * axis  # (12, 2, 3)
    return pts.transpose(2, 0, 1)


def _draw(result: ArmSceneResult, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch, Polygon
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ts = result.task_scene
    arm, scene = ts.arm, ts.scene
    fig = plt.figure(figsize=(14, 6.6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)

    def colour(i: int) -> str:
        obj = scene.objects[i]
        if obj.electronic:
            return ELECTRONIC
        return TARGET if i == scene.target else BOX

    table = scene.table
    ax.add_collection3d(
        Poly3DCollection(_box_faces(table.corners()), facecolor=TABLE, alpha=0.25, lw=0.3)
    )
    for i, obj in enumerate(scene.objects):
        ax.add_collection3d(
            Poly3DCollection(
                _box_faces(obj.corners()), facecolor=colour(i), edgecolor="k", alpha=0.7, lw=0.4
            )
        )
        foot = obj.corners()[[0, 2, 6, 4], :2]
        top.add_patch(Polygon(foot, closed=True, facecolor=colour(i), edgecolor="k", alpha=0.8))
        # The hand ends on the goal spot: label it beside its footprint, not under the marker.
        spot = ts.task.side is None and i == scene.target
        where = obj.center[:2] - ([0.0, 0.5 * obj.size[1] + 0.03] if spot else 0.0)
        top.annotate(obj.name, where, ha="center", va="center", fontsize=7)

    n_traj = len(result.trajectory)
    pose_idx = np.unique(
        np.linspace(0, n_traj - 1, max(result.config.n_poses, 2)).round().astype(int)
    )
    u, v = np.mgrid[0 : 2 * np.pi : 10j, 0 : np.pi : 6j]
    unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    frames = forward_kinematics(arm, result.trajectory[pose_idx])
    centers = sphere_centers(arm, frames)
    carried = CARRIED.get(ts.task.name)
    for k, idx in enumerate(pose_idx):
        first, last = idx == pose_idx[0], idx == pose_idx[-1]
        tint = START if first else (GOAL if last else MID)
        alpha = 0.5 if (first or last) else 0.15
        for c, r in zip(centers[k], arm.sphere_radii, strict=True):
            xyz = c + r * unit
            ax.plot_surface(
                *xyz.transpose(2, 0, 1), color=tint, alpha=alpha, linewidth=0, shade=True
            )
        chain = np.concatenate([arm.base[None, :3, 3], frames[k, :, :3, 3]])
        ax.plot(*chain.T, color="k", lw=1.2, alpha=0.8)
        top.plot(*chain[:, :2].T, color=tint, lw=3, alpha=0.6)
        if carried is not None:
            tcp = frames[k, -1]
            _, radius, height = carried
            ax.plot_surface(
                *_cylinder(tcp[:3, 3], tcp[:3, :3] @ arm.tool_axis, radius, height),
                color="#c03030", alpha=0.9, linewidth=0,
            )  # fmt: skip
            top.add_patch(Circle(tcp[:2, 3], radius, color="#c03030", alpha=0.9, zorder=4))

    hand = result.hand_path
    ax.plot(*hand.T, color="#303030", lw=1.2)
    ax.scatter(*hand.T, s=6, color="#303030", depthshade=False)
    top.plot(*hand[:, :2].T, color="#303030", lw=1.0, marker=".", ms=3, zorder=2)
    if result.above_electronics.any():
        pts = hand[result.above_electronics]
        ax.scatter(*pts.T, s=16, color="#1f4fff", depthshade=False)
        top.scatter(*pts[:, :2].T, s=16, color="#1f4fff", zorder=3)
    if result.in_collision.any():
        pts = hand[result.in_collision]
        ax.scatter(*pts.T, s=24, color="#ff2020", marker="x", depthshade=False)
        top.scatter(*pts[:, :2].T, s=24, color="#ff2020", marker="x", zorder=3)
    for view, pts in ((ax, hand), (top, hand[:, :2])):
        view.plot(*pts[0], "o", color=START, mec="k", ms=9, zorder=5)
        view.plot(*pts[-1], "s", color=GOAL, mec="k", ms=9, zorder=5)

    marks = [
        Patch(color=START, alpha=0.7, label="arm at the start"),
        Patch(color=GOAL, alpha=0.7, label="arm at the goal"),
    ]
    if len(pose_idx) > 2:
        marks.append(Patch(color=MID, alpha=0.5, label="arm on the way"))
    marks += [
        Line2D([], [], color="#303030", lw=1.2, marker=".", ms=4, label="hand path"),
        Line2D([], [], ls="", marker="o", color=START, mec="k", ms=8, label="hand at the start"),
        Line2D([], [], ls="", marker="s", color=GOAL, mec="k", ms=8, label="hand at the goal"),
    ]
    if result.above_electronics.any():
        marks.append(
            Line2D([], [], ls="", marker="o", color="#1f4fff", ms=5, label="hand above electronics")
        )
    if result.in_collision.any():
        marks.append(Line2D([], [], ls="", marker="x", color="#ff2020", ms=6, label="in collision"))
    if carried is not None:
        marks.append(Patch(color="#c03030", label=f"{carried[0]} carried in the hand"))

    lo = np.minimum(table.corners().min(axis=0), hand.min(axis=0)) - 0.05
    hi = np.maximum(table.corners().max(axis=0), centers.reshape(-1, 3).max(axis=0)) + 0.05
    lo[:2] = np.minimum(lo[:2], -0.3)
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.zaxis.set_rotate_label(False)  # else it reads mirrored from this viewpoint
    ax.set_zlabel("z (m)", rotation=90)
    ax.view_init(elev=22, azim=-125)
    ax.legend(handles=marks, loc="upper left", fontsize=7.5, framealpha=0.9)
    m = result.metrics
    numbers = f"straight line: {m.in_collision_pct:.0f}% of points in collision"
    if ts.task.side is not None:
        numbers += (
            f", {m.wrong_side_pct:.0f}% on the wrong side (all points; 'completes task' "
            "counts only the last 25%, as paper 001 defines)"
        )
    else:
        numbers += f", mean tilt of the hand from vertical {m.normal_deviation_deg:.1f} deg"
        if ts.task.avoid_electronics:
            numbers += f", {m.above_electronics_pct:.0f}% above electronics"
    ax.set_title(
        f"{arm.name}: {ts.task.description.lower()} (seed {result.config.seed})\n"
        + textwrap.fill(numbers, 85),
        fontsize=9.5,
    )
    tc = table.corners()
    top.set(xlim=(min(tc[:, 0].min(), -0.2), tc[:, 0].max()), ylim=(tc[:, 1].min(), tc[:, 1].max()))
    top.set_aspect("equal")
    top.plot(0, 0, "k^", ms=9)
    top.set_xlabel("x (m), away from the robot")
    top.set_ylabel("y (m), robot's left")
    top.set_title("top view", fontsize=10)
    kinds = [Patch(facecolor=TARGET, edgecolor="k", label=scene.objects[scene.target].name)]
    if any(o.electronic for o in scene.objects):
        kinds.append(Patch(facecolor=ELECTRONIC, edgecolor="k", label="laptop (electronics)"))
    kinds += [
        Patch(facecolor=BOX, edgecolor="k", label="obstacle box"),
        Line2D([], [], ls="", marker="^", color="k", ms=8, label="robot base"),
        Line2D([], [], color=START, lw=3, alpha=0.6, label="arm at the start (links)"),
        Line2D([], [], color=GOAL, lw=3, alpha=0.6, label="arm at the goal (links)"),
    ]
    if len(pose_idx) > 2:
        kinds.append(Line2D([], [], color=MID, lw=3, alpha=0.6, label="arm on the way (links)"))
    kinds += [m for m in marks if m.get_label().startswith(("hand", "in collision", "can", "cup"))]
    top.legend(handles=kinds, loc="lower right", fontsize=7.5, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
