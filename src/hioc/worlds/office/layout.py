"""Office floor plans (shapely polygons) and the 15 cm grid world over their free space (Sec. 5.3).

A layout is a room outline, the objects in it (desks, cabinets, tables, partition walls) and the
named goals where walks start and end: doors on the outline and seats at the desks. The grid covers
the outline's bounding box with square cells of side ``cell`` (15 cm in the paper); a cell is free
when its centre lies inside the outline and outside every object, and free cells are joined to
their 8 neighbours (:meth:`hioc.Graph.from_grid`).

State features of a cell (Sec. 5.3: "The laser map was discretized into 15cm by 15cm cells and
convolved with a collection of simple Gaussian smoothing filters. These filtered values and one
feature representing the presence of an object make up the state-based feature set."):

* a constant 1 (every step costs its length),
* the obstacle map (1 at blocked cells and outside the room) convolved with a Gaussian of standard
  deviation ``sigma`` for every ``sigma`` in ``blur_widths`` (metres): how close and how much
  clutter is around,
* object presence: 1 where an object (not the outer wall) lies within ``presence_radius`` metres.

All features lie in [0, 1], so positive weights give positive costs (Dijkstra stays valid).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

import hioc
from hioc.errors import InvalidParameterError

__all__ = ["LAYOUTS", "OfficeLayout", "OfficeWorld", "office_layout", "office_world"]


def _shapely():
    try:
        import shapely
        from shapely import geometry
    except ImportError as exc:  # pragma: no cover - shapely ships with the pedestrians extra
        raise InvalidParameterError(
            "the office world needs shapely: pip install 'hioc[pedestrians]'."
        ) from exc
    return shapely, geometry


def _polygon(value: Any, what: str):
    _, geometry = _shapely()
    if isinstance(value, geometry.base.BaseGeometry):
        poly = value
    else:
        try:
            poly = geometry.Polygon(np.asarray(value, dtype=np.float64))
        except (ValueError, TypeError) as exc:
            raise InvalidParameterError(
                f"{what} must be a shapely Polygon or a (k, 2) array of corner points with k >= 3; "
                f"got {value!r}."
            ) from exc
    if not isinstance(poly, geometry.Polygon | geometry.MultiPolygon) or poly.is_empty:
        raise InvalidParameterError(f"{what} must be a non-empty polygon; got {poly.wkt[:80]}.")
    if not poly.is_valid or poly.area <= 0:
        raise InvalidParameterError(
            f"{what} is not a valid polygon of positive area ({poly.wkt[:80]}); check that its "
            "corners go around once without crossing."
        )
    return poly


@dataclass(frozen=True, eq=False)
class OfficeLayout:
    """A floor plan: outline, objects and named goals, in metres.

    Parameters
    ----------
    name : str
    outline : shapely Polygon or array (k, 2)
        The room's inner walls.
    objects : mapping of str to polygon
        Desks, cabinets, tables, partitions (any names); walkers cannot enter them.
    doors : mapping of str to (x, y)
        Door points on (or just inside) the outline: walks start and end there.
    desks : mapping of str to (x, y)
        Seats next to desks: walks start and end there too.

    Raises
    ------
    InvalidParameterError
        A polygon that is not valid, an object outside the room, a goal outside the room or
        inside an object, no goals at all.
    """

    name: str
    outline: Any
    objects: Mapping[str, Any]
    doors: Mapping[str, Sequence[float]]
    desks: Mapping[str, Sequence[float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _, geometry = _shapely()
        outline = _polygon(self.outline, f"the outline of layout {self.name!r}")
        objects = {str(k): _polygon(v, f"object {k!r}") for k, v in dict(self.objects).items()}
        goals: dict[str, tuple[float, float]] = {}
        for kind, table in (("door", self.doors), ("desk", self.desks)):
            for key, point in dict(table).items():
                xy = np.asarray(point, dtype=np.float64)
                if xy.shape != (2,) or not np.all(np.isfinite(xy)):
                    raise InvalidParameterError(
                        f"{kind} {key!r} must be a finite (x, y) point; got {point!r}."
                    )
                p = geometry.Point(xy)
                if outline.distance(p) > 1e-9:
                    raise InvalidParameterError(
                        f"{kind} {key!r} at ({xy[0]:g}, {xy[1]:g}) lies outside the outline of "
                        f"layout {self.name!r}; move it into the room."
                    )
                for oname, obj in objects.items():
                    if obj.contains(p):
                        raise InvalidParameterError(
                            f"{kind} {key!r} at ({xy[0]:g}, {xy[1]:g}) lies inside object "
                            f"{oname!r}; a goal must be a free point next to the object."
                        )
                if key in goals:
                    raise InvalidParameterError(f"goal name {key!r} is used twice; rename one.")
                goals[str(key)] = (float(xy[0]), float(xy[1]))
        if len(goals) < 2:
            raise InvalidParameterError(
                f"layout {self.name!r} needs at least two goals (doors or desks) for walks between "
                f"them; got {sorted(goals)}."
            )
        object.__setattr__(self, "outline", outline)
        object.__setattr__(self, "objects", objects)
        object.__setattr__(self, "doors", {k: goals[k] for k in dict(self.doors)})
        object.__setattr__(self, "desks", {k: goals[k] for k in dict(self.desks)})

    @property
    def goals(self) -> dict[str, tuple[float, float]]:
        """Every named goal, doors first: name -> (x, y)."""
        return {**self.doors, **self.desks}

    def walkable(self):
        """The free floor: the outline minus every object (a shapely polygon)."""
        shapely, _ = _shapely()
        free = self.outline
        if self.objects:
            free = free.difference(shapely.union_all(list(self.objects.values())))
        return free


def _box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def _open_office() -> OfficeLayout:
    """12 m x 9 m: two rows of desks, cabinets on the walls, three doors."""
    objects: dict[str, Any] = {}
    desks: dict[str, tuple[float, float]] = {}
    for i, x in enumerate((2.5, 5.5, 8.5)):
        objects[f"desk_n{i}"] = _box(x, 6.0, x + 1.6, 6.8)
        desks[f"seat_n{i}"] = (x + 0.8, 5.55)
        objects[f"desk_s{i}"] = _box(x, 2.2, x + 1.6, 3.0)
        desks[f"seat_s{i}"] = (x + 0.8, 3.45)
    objects["cabinet_w"] = _box(0.0, 4.0, 0.5, 5.2)
    objects["cabinet_e"] = _box(11.4, 3.6, 12.0, 5.4)
    objects["plant"] = _box(5.8, 4.3, 6.3, 4.8)
    doors = {"door_w": (0.3, 7.8), "door_s": (6.0, 0.3), "door_e": (11.7, 1.2)}
    return OfficeLayout("open_office", _box(0.0, 0.0, 12.0, 9.0), objects, doors, desks)


def _meeting_room() -> OfficeLayout:
    """9 m x 7 m: one long table with seats around it, a cabinet, two doors."""
    objects = {"table": _box(2.5, 2.6, 6.5, 4.4), "cabinet": _box(8.4, 5.0, 9.0, 6.6)}
    desks = {
        "seat_n": (4.5, 4.85),
        "seat_s": (4.5, 2.15),
        "seat_w": (2.05, 3.5),
        "seat_e": (6.95, 3.5),
    }
    doors = {"door_w": (0.3, 6.0), "door_e": (8.7, 0.8)}
    return OfficeLayout("meeting_room", _box(0.0, 0.0, 9.0, 7.0), objects, doors, desks)


def _two_rooms() -> OfficeLayout:
    """10 m x 8 m split by a partition wall with a 1.4 m opening; desks on both sides."""
    objects = {
        "partition_s": _box(4.9, 0.0, 5.1, 3.3),
        "partition_n": _box(4.9, 4.7, 5.1, 8.0),
        "desk_w": _box(1.5, 5.5, 3.0, 6.3),
        "desk_e": _box(7.0, 1.5, 8.5, 2.3),
        "cabinet": _box(9.5, 5.0, 10.0, 7.0),
    }
    desks = {"seat_w": (2.25, 5.05), "seat_e": (7.75, 2.75)}
    doors = {"door_w": (0.3, 1.0), "door_e": (9.7, 7.6)}
    return OfficeLayout("two_rooms", _box(0.0, 0.0, 10.0, 8.0), objects, doors, desks)


#: The built-in layouts by name.
LAYOUTS = {"open_office": _open_office, "meeting_room": _meeting_room, "two_rooms": _two_rooms}


def office_layout(name: str = "open_office") -> OfficeLayout:
    """A built-in layout: ``"open_office"``, ``"meeting_room"`` or ``"two_rooms"``."""
    if name not in LAYOUTS:
        raise InvalidParameterError(
            f"unknown office layout {name!r}; choose one of {sorted(LAYOUTS)} or build an "
            "OfficeLayout from your own polygons."
        )
    return LAYOUTS[name]()


@dataclass(frozen=True, eq=False)
class OfficeWorld:
    """The grid world of a layout: graph, features, free cells and goal cells.

    Node ``r * width + c`` is the cell of row ``r`` (``y``) and column ``c`` (``x``); its centre is
    ``(x0 + (c + 0.5) * cell, y0 + (r + 0.5) * cell)``. Build it with :func:`office_world`.

    Attributes
    ----------
    layout : OfficeLayout
    cell : float
        Cell side in metres.
    origin : (x0, y0)
    shape : (height, width)
    blocked : array of bool, shape (height, width)
    cell_features : array of float, shape (height, width, d)
    feature_names : tuple of str
    graph : hioc.Graph
        8-connected over the free cells, edge features = entered cell's features x step length
        (in cells), node positions ``(r, c)``.
    goal_nodes : dict of str to int
        The free cell of every goal.
    """

    layout: OfficeLayout
    cell: float
    origin: tuple[float, float]
    shape: tuple[int, int]
    blocked: np.ndarray
    cell_features: np.ndarray
    feature_names: tuple[str, ...]
    graph: hioc.Graph
    goal_nodes: dict[str, int]

    @property
    def n_features(self) -> int:
        return int(self.cell_features.shape[2])

    def centres(self, nodes: Any) -> np.ndarray:
        """Centres (x, y) in metres of cells ``nodes`` (m,), shape (m, 2)."""
        nodes = np.asarray(nodes, dtype=np.int64)
        r, c = np.divmod(nodes, self.shape[1])
        return np.column_stack(
            [self.origin[0] + (c + 0.5) * self.cell, self.origin[1] + (r + 0.5) * self.cell]
        )

    def cells_of(self, points: Any) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of the cell holding each point (m, 2); may lie outside the grid."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        c = np.floor((p[:, 0] - self.origin[0]) / self.cell).astype(np.int64)
        r = np.floor((p[:, 1] - self.origin[1]) / self.cell).astype(np.int64)
        return r, c

    def nearest_free(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Node of the free cell nearest to each (row, col) inside the grid, shape (m,)."""
        r_idx, c_idx = self._nearest_free_index
        return r_idx[rows, cols] * self.shape[1] + c_idx[rows, cols]

    @property
    def _nearest_free_index(self) -> tuple[np.ndarray, np.ndarray]:
        cached = self.__dict__.get("_nearest_cache")
        if cached is None:
            _, idx = ndimage.distance_transform_edt(self.blocked, return_indices=True)
            cached = (idx[0], idx[1])
            object.__setattr__(self, "_nearest_cache", cached)
        return cached


def office_world(
    layout: OfficeLayout | str = "open_office",
    *,
    cell: float = 0.15,
    blur_widths: Sequence[float] = (0.15, 0.3, 0.6, 1.2),
    presence_radius: float = 0.3,
) -> OfficeWorld:
    """The 8-connected grid over a layout's free space, with the Sec. 5.3 state features.

    Parameters
    ----------
    layout : OfficeLayout or str
        A layout or the name of a built-in one.
    cell : float
        Cell side in metres (the paper: 0.15), in (0, 2].
    blur_widths : sequence of float
        Standard deviations (metres) of the Gaussian filters applied to the obstacle map.
    presence_radius : float
        An object within this distance (metres) of a cell's centre sets its presence feature.

    Returns
    -------
    OfficeWorld

    Raises
    ------
    InvalidParameterError
        Bad sizes, a layout with no free cell, a goal whose cell is blocked.
    """
    shapely, _ = _shapely()
    if isinstance(layout, str):
        layout = office_layout(layout)
    if not isinstance(layout, OfficeLayout):
        raise InvalidParameterError(
            f"layout must be an OfficeLayout or a layout name; got {type(layout).__name__}."
        )
    if not isinstance(cell, int | float) or isinstance(cell, bool) or not 0 < cell <= 2:
        raise InvalidParameterError(f"cell must be a float in (0, 2] metres; got {cell!r}.")
    widths = tuple(float(s) for s in blur_widths)
    if not widths or not all(np.isfinite(s) and s > 0 for s in widths):
        raise InvalidParameterError(
            f"blur_widths must be one or more positive widths in metres; got {blur_widths!r}."
        )
    if not isinstance(presence_radius, int | float) or not presence_radius >= 0:
        raise InvalidParameterError(
            f"presence_radius must be a non-negative float (metres); got {presence_radius!r}."
        )
    x0, y0, x1, y1 = layout.outline.bounds
    w = int(np.ceil((x1 - x0) / cell - 1e-9))
    h = int(np.ceil((y1 - y0) / cell - 1e-9))
    if h * w > 2_000_000:
        raise InvalidParameterError(
            f"a {h} x {w} grid at cell = {cell:g} m is too large (over 2,000,000 cells); use a "
            "larger cell or a smaller layout."
        )
    rows, cols = np.mgrid[0:h, 0:w]
    cx = x0 + (cols + 0.5) * cell
    cy = y0 + (rows + 0.5) * cell
    inside = shapely.contains_xy(layout.outline, cx, cy) | shapely.intersects_xy(
        layout.outline.boundary, cx, cy
    )
    in_object = np.zeros((h, w), dtype=bool)
    near_object = np.zeros((h, w), dtype=bool)
    for obj in layout.objects.values():
        in_object |= shapely.contains_xy(obj, cx, cy) | shapely.intersects_xy(obj, cx, cy)
        if presence_radius > 0:
            near_object |= shapely.dwithin(obj, shapely.points(cx, cy), presence_radius)
    blocked = ~inside | in_object
    if not np.any(~blocked):
        raise InvalidParameterError(
            f"layout {layout.name!r} has no free cell at cell = {cell:g} m: its objects cover the "
            "whole outline (or the outline is narrower than a cell); remove objects or use a "
            "smaller cell."
        )
    occupancy = blocked.astype(np.float64)
    feats = [np.ones((h, w))]
    names = ["step length"]
    for s in widths:
        feats.append(ndimage.gaussian_filter(occupancy, s / cell, mode="constant", cval=1.0))
        names.append(f"obstacles blurred, sigma {s:g} m")
    feats.append((near_object & ~blocked).astype(np.float64))
    names.append(f"object within {presence_radius:g} m")
    cell_features = np.clip(np.stack(feats, axis=2), 0.0, 1.0)
    graph = hioc.Graph.from_grid((h, w), cell_features, connectivity=8, blocked=blocked)
    goal_nodes: dict[str, int] = {}
    for name, (gx, gy) in layout.goals.items():
        c = int(np.floor((gx - x0) / cell))
        r = int(np.floor((gy - y0) / cell))
        r, c = min(max(r, 0), h - 1), min(max(c, 0), w - 1)
        if blocked[r, c]:
            raise InvalidParameterError(
                f"goal {name!r} at ({gx:g}, {gy:g}) falls in blocked cell (row {r}, column {c}) at "
                f"cell = {cell:g} m (inside or on an object or the wall); move it at least one "
                "cell away from the objects."
            )
        goal_nodes[name] = r * w + c
    return OfficeWorld(
        layout=layout,
        cell=float(cell),
        origin=(float(x0), float(y0)),
        shape=(h, w),
        blocked=blocked,
        cell_features=cell_features,
        feature_names=tuple(names),
        graph=graph,
        goal_nodes=goal_nodes,
    )
