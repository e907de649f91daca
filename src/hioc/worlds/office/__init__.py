"""An office floor plan for pedestrian prediction (paper 000, Sec. 5.3), walkers from JuPedSim.

* :mod:`hioc.worlds.office.layout`: :class:`OfficeLayout` (walls, desks, cabinets and doors as
  shapely polygons; built-in layouts and the user's own geometry) and :class:`OfficeWorld` (a 15 cm,
  8-connected grid over the free space with the state features of Sec. 5.3: the obstacle map
  convolved with Gaussian filters of several widths, plus an object-presence feature);
* :mod:`hioc.worlds.office.walkers`: JuPedSim walkers between doors and desks (several at a time,
  varied desired speeds and waypoints) kept as :class:`hioc.Trajectory` records, and their projection
  onto the grid as :class:`hioc.Demonstration` cell paths.

Needs the ``pedestrians`` extra (``pip install 'hioc[pedestrians]'``) for the simulation; the layouts
and the grid need only shapely.
"""

from hioc.worlds.office.layout import (
    LAYOUTS,
    OfficeLayout,
    OfficeWorld,
    office_layout,
    office_world,
)
from hioc.worlds.office.walkers import (
    SimulationError,
    WalkerTrack,
    project_track,
    simulate_walkers,
)

__all__ = [
    "LAYOUTS",
    "OfficeLayout",
    "OfficeWorld",
    "SimulationError",
    "WalkerTrack",
    "office_layout",
    "office_world",
    "project_track",
    "simulate_walkers",
]
