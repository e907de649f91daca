"""OSM ways split into road segments between junctions (the first step of ``RoadNetwork.from_tables``).

A *junction* is a way's end point or a node that ways share (or that one way revisits); every way is
cut at its junctions into segments, a closed loop between one junction is cut in two, and the
segments' attributes come from their way's tags (:mod:`hioc.worlds.roads.tags`).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from hioc.errors import InvalidGraphError
from hioc.worlds.roads.tags import (
    DRIVABLE_HIGHWAYS,
    ROAD_CLASSES,
    classify_highway,
    lanes_tag,
    parse_maxspeed,
    parse_oneway,
)

__all__ = ["segments_from_ways"]

_EARTH_RADIUS_M = 6_371_000.0


def segments_from_ways(
    nodes: Mapping[str, Any], ways: Iterable[Mapping[str, Any]]
) -> dict[str, np.ndarray]:
    """The undirected segments of the drivable ways, as keyword arguments of ``from_segments``.

    Parameters
    ----------
    nodes, ways
        As for :meth:`hioc.worlds.roads.RoadNetwork.from_tables`.

    Returns
    -------
    dict of str to array
        ``junction_xy`` (J, 2), ``seg_from``/``seg_to`` (R,), the per-segment tags ``oneway``,
        ``speed_kmh``, ``road_class``, ``lanes``, ``lanes_forward``, ``lanes_backward``,
        ``way_id`` (R,), the polylines ``coords`` (P, 2) with ``coords_ptr`` (R + 1,), and
        ``junction_id`` (J,), the OSM node id of every junction.

    Raises
    ------
    InvalidGraphError
        No drivable way, a way referring to a node missing from ``nodes``, or malformed tables.
    """
    node_ids, xy = _node_table(nodes)
    index = {int(i): k for k, i in enumerate(node_ids.tolist())}
    chains: list[np.ndarray] = []
    # way id, oneway, speed, class, lanes, lanes:forward, lanes:backward (0: not tagged)
    attrs: list[tuple[int, int, float, int, int, int, int]] = []
    n_ways = 0
    for way in ways:
        n_ways += 1
        if not isinstance(way, Mapping) or "nodes" not in way:
            raise InvalidGraphError(
                f"every way must be a mapping with a 'nodes' list and OSM tags; got {way!r:.80}."
            )
        highway = way.get("highway")
        road_class = classify_highway(highway)
        if road_class is None:
            continue
        way_id = int(way.get("id", -1))
        try:
            chain = np.array([index[int(n)] for n in way["nodes"]], dtype=np.int64)
        except KeyError as err:
            raise InvalidGraphError(
                f"way {way_id} refers to node {err.args[0]}, which is not in the node "
                "table; give "
                "every node a way uses (or drop the way)."
            ) from None
        if chain.size < 2:
            continue
        hw = highway.strip().lower()
        attrs.append(
            (
                way_id,
                parse_oneway(way.get("oneway"), hw, way.get("junction")),
                parse_maxspeed(way.get("maxspeed"), hw),
                ROAD_CLASSES.index(road_class),
                lanes_tag(way.get("lanes")),
                lanes_tag(way.get("lanes:forward")),
                lanes_tag(way.get("lanes:backward")),
            )
        )
        chains.append(chain)
    if not chains:
        raise InvalidGraphError(
            f"the network has no drivable roads: none of its {n_ways} ways has a drivable "
            f"highway tag ({', '.join(sorted(DRIVABLE_HIGHWAYS))}). Use an extract that "
            "contains "
            "streets, or check the tags."
        )
    # Junctions: way end points and nodes used more than once (shared by ways or revisited).
    flat = np.concatenate(chains)
    uses = np.bincount(flat, minlength=node_ids.size)
    is_junction = uses >= 2
    for chain in chains:
        is_junction[chain[0]] = is_junction[chain[-1]] = True
    seg_nodes: list[np.ndarray] = []
    seg_attr: list[int] = []
    for k, chain in enumerate(chains):
        cuts = np.flatnonzero(is_junction[chain])
        for a, b in itertools.pairwise(cuts):
            piece = chain[a : b + 1]
            if piece[0] == piece[-1]:  # a closed loop between one junction: split it in two
                if piece.size < 4:
                    continue
                mid = piece.size // 2
                is_junction[piece[mid]] = True
                seg_nodes += [piece[: mid + 1], piece[mid:]]
                seg_attr += [k, k]
            else:
                seg_nodes.append(piece)
                seg_attr.append(k)
    a = np.asarray([attrs[k] for k in seg_attr], dtype=np.float64)
    lengths = np.array([len(p) for p in seg_nodes], dtype=np.int64)
    ptr = np.concatenate([[0], np.cumsum(lengths)])
    pts = np.concatenate(seg_nodes)
    # Renumber junctions 0..J-1.
    junction_nodes = np.flatnonzero(is_junction)
    jindex = np.full(node_ids.size, -1, dtype=np.int64)
    jindex[junction_nodes] = np.arange(junction_nodes.size)
    seg_from = jindex[pts[ptr[:-1]]]
    seg_to = jindex[pts[ptr[1:] - 1]]
    return dict(
        junction_xy=xy[junction_nodes],
        seg_from=seg_from,
        seg_to=seg_to,
        oneway=a[:, 1].astype(np.int64),
        speed_kmh=a[:, 2],
        road_class=a[:, 3].astype(np.int64),
        lanes=a[:, 4].astype(np.int64),
        lanes_forward=a[:, 5].astype(np.int64),
        lanes_backward=a[:, 6].astype(np.int64),
        coords=xy[pts],
        coords_ptr=ptr,
        way_id=a[:, 0].astype(np.int64),
        junction_id=node_ids[junction_nodes],
    )


def _node_table(nodes: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Node ids (M,) and metric coordinates (M, 2) from an OSM-like node table."""
    if not isinstance(nodes, Mapping) or "id" not in nodes:
        raise InvalidGraphError(
            "nodes must be a mapping with an 'id' column and 'lon'/'lat' or 'x'/'y' columns."
        )
    ids = np.asarray(nodes["id"])
    if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise InvalidGraphError(f"node ids must be a 1-D integer array; got dtype {ids.dtype}.")
    if "x" in nodes and "y" in nodes:
        xy = np.column_stack([np.asarray(nodes["x"], float), np.asarray(nodes["y"], float)])
    elif "lon" in nodes and "lat" in nodes:
        lon = np.asarray(nodes["lon"], dtype=np.float64)
        lat = np.asarray(nodes["lat"], dtype=np.float64)
        if lon.size and (np.nanmax(np.abs(lat)) > 90 or np.nanmax(np.abs(lon)) > 180):
            raise InvalidGraphError(
                "node 'lat' must lie in [-90, 90] and 'lon' in [-180, 180] degrees."
            )
        lon0 = np.nanmean(lon) if lon.size else 0.0
        lat0 = np.nanmean(lat) if lat.size else 0.0
        # Local equirectangular projection: metres east and north of the mean position (exact
        # enough within a city).
        xy = np.column_stack(
            [
                np.radians(lon - lon0) * _EARTH_RADIUS_M * np.cos(np.radians(lat0)),
                np.radians(lat - lat0) * _EARTH_RADIUS_M,
            ]
        )
    else:
        raise InvalidGraphError(
            "nodes need 'lon' and 'lat' (degrees) or 'x' and 'y' (metres) columns."
        )
    if xy.shape[0] != ids.size or not np.all(np.isfinite(xy)):
        raise InvalidGraphError("node coordinates must be finite, one per node id.")
    if np.unique(ids).size != ids.size:
        raise InvalidGraphError("node ids must be unique.")
    return ids.astype(np.int64), xy
