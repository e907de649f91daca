"""Generated city-sized road networks, for scale benchmarks and Table 1 at the paper's size.

:func:`grid_city` lays junctions on a jittered square grid and joins horizontal and vertical
neighbours: every 8th street is a primary road, every 4th a secondary one, the rest residential;
some residential streets are one-way (alternating directions, as in many grid cities) and a few
street pieces are missing. With ``size=305`` it has about 315,000-322,000 directed segments,
depending on ``rng`` (322,065 with ``rng=np.random.default_rng([0, 2])``, as the taxi experiment's
Table 1 uses; 315,648 with ``hioc bench roads``'s), close to the K = 1 size of the paper's
Pittsburgh network (315,704, Table 1); ``size=282`` gives 272,760 (with the first of those seeds).
"""

from __future__ import annotations

import numpy as np

from hioc.errors import InvalidParameterError
from hioc.worlds.roads.network import RoadNetwork
from hioc.worlds.roads.tags import ROAD_CLASSES

__all__ = ["grid_city"]


def grid_city(
    size: int,
    *,
    rng: np.random.Generator,
    spacing_m: float = 120.0,
    p_missing: float = 0.04,
    p_oneway: float = 0.3,
) -> RoadNetwork:
    """A ``size x size``-junction grid city.

    Parameters
    ----------
    size : int
        Junctions per side (at least 3).
    rng : numpy.random.Generator
    spacing_m : float
        Distance between neighbouring junctions before jitter (metres).
    p_missing : float
        Probability that a residential street piece is missing.
    p_oneway : float
        Probability that a residential street is one-way (the whole street, alternating direction).

    Returns
    -------
    RoadNetwork
        Restricted to its largest strongly connected part.
    """
    if not isinstance(size, int | np.integer) or size < 3:
        raise InvalidParameterError(f"size must be an int >= 3; got {size!r}.")
    n = int(size)
    r, c = np.mgrid[0:n, 0:n]
    xy = np.column_stack([c.ravel(), r.ravel()]).astype(np.float64) * spacing_m
    xy += rng.uniform(-0.2, 0.2, size=xy.shape) * spacing_m
    jid = np.arange(n * n).reshape(n, n)

    def street_class(index: np.ndarray) -> np.ndarray:
        cls = np.full(index.shape, ROAD_CLASSES.index("residential"))
        cls[index % 4 == 0] = ROAD_CLASSES.index("secondary")
        cls[index % 8 == 0] = ROAD_CLASSES.index("primary")
        return cls

    # Horizontal pieces along row r (street r), vertical pieces along column c (street c).
    street_oneway = np.where(rng.random(2 * n) < p_oneway, np.where(np.arange(2 * n) % 2, 1, -1), 0)
    u = np.concatenate([jid[:, :-1].ravel(), jid[:-1, :].ravel()])
    v = np.concatenate([jid[:, 1:].ravel(), jid[1:, :].ravel()])
    street = np.concatenate([r[:, :-1].ravel(), n + c[:-1, :].ravel()])
    cls = street_class(street % n)
    oneway = np.where(cls == ROAD_CLASSES.index("residential"), street_oneway[street], 0)
    # Lanes as OSM's ``lanes`` counts them: both directions of a two-way street (primary 4, so 2
    # each way; others 2, so 1 each way), the one direction of a one-way street (1).
    lanes = np.where(cls == ROAD_CLASSES.index("primary"), 4, 2)
    lanes = np.where(oneway != 0, lanes // 2, lanes)
    keep = (cls != ROAD_CLASSES.index("residential")) | (rng.random(u.size) >= p_missing)
    return RoadNetwork.from_segments(
        junction_xy=xy,
        seg_from=u[keep],
        seg_to=v[keep],
        oneway=oneway[keep],
        road_class=cls[keep],
        lanes=lanes[keep],
        largest_component=True,
        name=f"grid city {n}x{n}",
    )
