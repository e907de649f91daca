"""Table-top scenes: a table, box-shaped objects (some electronic), a target object, and an arm.

The world frame has its origin at the arm's mount, x pointing away from the robot over the table, y
to the robot's left and z up. The table top is the plane ``z = 0``. Every object is an oriented box
(centre, full extents, yaw about z), like the bounding boxes of segmented point clouds in paper 002.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from hioc._validation import as_float_array
from hioc.errors import InvalidParameterError
from hioc.worlds.arm.kinematics import Arm

__all__ = ["Box", "Scene", "default_table"]


@dataclass(frozen=True, eq=False)
class Box:
    """An oriented box.

    Parameters
    ----------
    center : array of float, shape (3,)
        Centre in the world (metres).
    size : array of float, shape (3,)
        Full extents along the box's own x, y, z axes (metres, > 0).
    yaw : float
        Rotation about the world z axis (radians).
    name : str
        Label in reports and pictures.
    electronic : bool
        Whether the object is an electronic device (laptop, remote) the cup must not pass above.
    """

    center: np.ndarray
    size: np.ndarray
    yaw: float = 0.0
    name: str = "box"
    electronic: bool = False

    def __post_init__(self) -> None:
        owner = f"Box {self.name!r}"
        center = as_float_array(self.center, f"The 'center' of {owner}", "(3,)")
        size = as_float_array(self.size, f"The 'size' of {owner}", "(3,)")
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise InvalidParameterError(
                f"The 'center' of Box {self.name!r} must be a finite 3-vector; got {self.center!r}."
            )
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise InvalidParameterError(
                f"The 'size' of Box {self.name!r} must be three positive extents; "
                f"got {self.size!r}."
            )
        if isinstance(self.yaw, bool) or not isinstance(self.yaw, numbers.Real):
            raise InvalidParameterError(
                f"The 'yaw' parameter of {owner} must be a float. Got {self.yaw!r} instead."
            )
        if not isinstance(self.electronic, bool | np.bool_):
            raise InvalidParameterError(
                f"The 'electronic' parameter of {owner} must be a bool. Got {self.electronic!r} "
                "instead."
            )
        if not (abs(self.yaw) < 1e300 and math.isfinite(float(self.yaw))):  # 10**400 too
            raise InvalidParameterError(
                f"The 'yaw' of Box {self.name!r} must be finite; got {self.yaw}."
            )
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "electronic", bool(self.electronic))

    @property
    def half(self) -> np.ndarray:
        """Half extents (3,)."""
        return 0.5 * self.size

    @property
    def rotation(self) -> np.ndarray:
        """Rotation (3, 3) from the box frame to the world (columns: the box's axes)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def top(self) -> float:
        """Height of the top face (metres)."""
        return float(self.center[2] + self.half[2])

    def corners(self) -> np.ndarray:
        """The eight corners (8, 3) in the world."""
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        return self.center + (signs * self.half) @ self.rotation.T


def default_table() -> Box:
    """A 1.0 m x 1.4 m table in front of the robot, top at z = 0, near edge 0.25 m from the base."""
    return Box(center=np.array([0.75, 0.0, -0.025]), size=np.array([1.0, 1.4, 0.05]), name="table")


@dataclass(frozen=True, eq=False)
class Scene:
    """An arm in front of a table with objects on it.

    Parameters
    ----------
    arm : Arm
    objects : tuple of Box
        Objects on the table (obstacles). The target is one of them.
    target : int
        Index in ``objects`` of the target object (the object to approach, or the spot to carry to).
    table : Box
        The table (an obstacle too).

    Notes
    -----
    The box arrays used by the distance kernels are laid out with the table first: index 0 is the
    table and index ``k + 1`` is ``objects[k]``.
    """

    arm: Arm
    objects: tuple[Box, ...]
    target: int = 0
    table: Box = field(default_factory=default_table)

    def __post_init__(self) -> None:
        if not isinstance(self.arm, Arm):
            raise InvalidParameterError(f"Scene needs an Arm; got {type(self.arm).__name__}.")
        try:
            objects = tuple(self.objects)
        except TypeError:  # not a sequence at all
            objects = ()
        if not objects or not all(isinstance(b, Box) for b in objects):
            raise InvalidParameterError(
                "The 'objects' of Scene must be a non-empty sequence of Box (the target among "
                "them)."
            )
        if not isinstance(self.table, Box):
            raise InvalidParameterError(
                f"The 'table' of Scene must be a Box; got {type(self.table).__name__}. Leave it out "
                "for default_table()."
            )
        target = self.target
        if (
            isinstance(target, bool)
            or not isinstance(target, int | np.integer)
            or not 0 <= target < len(objects)
        ):
            raise InvalidParameterError(
                f"The 'target' parameter of Scene must be an index in 0..{len(objects) - 1}; got "
                f"{self.target!r}."
            )
        object.__setattr__(self, "objects", objects)
        object.__setattr__(self, "target", int(self.target))

    @property
    def boxes(self) -> tuple[Box, ...]:
        """The table followed by the objects."""
        return (self.table, *self.objects)

    @property
    def target_box(self) -> Box:
        """The target object."""
        return self.objects[self.target]

    @cached_property
    def box_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (K, 3), half extents (K, 3) and rotations (K, 3, 3) of :attr:`boxes`."""
        boxes = self.boxes
        return (
            np.stack([b.center for b in boxes]),
            np.stack([b.half for b in boxes]),
            np.stack([b.rotation for b in boxes]),
        )

    @cached_property
    def electronic_mask(self) -> np.ndarray:
        """Boolean (K,) over :attr:`boxes`: electronic objects."""
        return np.array([False] + [b.electronic for b in self.objects])

    def with_objects(self, objects: tuple[Box, ...], target: int | None = None) -> Scene:
        """A copy with other objects (and target index)."""
        return Scene(
            self.arm, tuple(objects), self.target if target is None else target, self.table
        )
