"""The one list of everything ``hioc reproduce``, ``hioc show`` and ``hioc bench`` can run.

Each entry names its command, its name on the command line, the module that implements it (on the
protocol of :mod:`hioc.runs.protocol`) and a one-line description. Listing the names imports
nothing; only the module that is run (or asked for its options) is imported, so a missing optional
extra of one module does not break the others. A new experiment, picture or benchmark is one line
here.

>>> [e.name for e in entries("show")]
['arm-scene', 'roadmap-2d']
"""

from __future__ import annotations

import importlib
import types
from dataclasses import dataclass
from typing import Any

from hioc.errors import HiocError
from hioc.runs.protocol import RunResult, make_config

__all__ = ["COMMANDS", "REGISTRY", "RunEntry", "entries", "entry", "run"]

#: The commands and what each runs.
COMMANDS: dict[str, str] = {
    "reproduce": "reproduce a table or figure of the papers",
    "show": "draw a world, a graph or a trajectory",
    "bench": "measure speed and scale",
}


@dataclass(frozen=True)
class RunEntry:
    """One runnable: ``hioc COMMAND NAME`` runs ``MODULE.run(MODULE.Config...)``.

    Attributes
    ----------
    command : str
        ``"reproduce"``, ``"show"`` or ``"bench"``.
    name : str
        The name on the command line (words joined by ``-``).
    module : str
        Dotted path of the module.
    description : str
        One line, the first line of the module's docstring.
    listed : bool
        Shown by ``hioc COMMAND --list`` (the demo has its own command, ``hioc demo``).
    requires : tuple of str
        Modules of optional extras the run needs (not installed by ``hioc[test]``); the test of
        every quick run skips an entry whose extra is missing, saying which.
    """

    command: str
    name: str
    module: str
    description: str
    listed: bool = True
    requires: tuple[str, ...] = ()

    def load(self) -> types.ModuleType:
        """Import the module (only now)."""
        return importlib.import_module(self.module)


REGISTRY: tuple[RunEntry, ...] = (
    RunEntry(
        "reproduce",
        "demo",
        "hioc.experiments.demo",
        "2-D navigation demo: learn a hidden cost map from sampled demonstrations with MaxEnt IOC.",
        listed=False,
    ),
    RunEntry(
        "reproduce",
        "nav2d",
        "hioc.experiments.nav2d",
        "Paper 000, Sec. 5.1 and Fig. 2: Gibbs IOC on a 2-D navigation problem vs the convex "
        "surrogates.",
    ),
    RunEntry(
        "reproduce",
        "taxi",
        "hioc.experiments.taxi",
        "Turn prediction on a real road network (paper 000, Sec. 5.2, Tables 1 and 2).",
    ),
    RunEntry(
        "reproduce",
        "taxi-sweep",
        "hioc.experiments.taxi_sweep",
        "How far the taxi models fall behind the Oracle as the simulated drivers grow less "
        "predictable.",
    ),
    RunEntry(
        "reproduce",
        "pedestrian",
        "hioc.experiments.pedestrian",
        "Pedestrian prediction in an office (paper 000, Sec. 5.3, Fig. 4), walkers simulated by "
        "JuPedSim.",
        requires=("jupedsim",),
    ),
    RunEntry(
        "reproduce",
        "manipulation",
        "hioc.experiments.manipulation_learning",
        "Paper 002, Sec. 3.1 and 4: learn manipulation costs from demonstrations over many arm "
        "scenes.",
    ),
    RunEntry(
        "reproduce",
        "manipulation-heldout",
        "hioc.experiments.manipulation_heldout",
        "Held-out likelihood of arm demonstrations: the learned cost against the constant-feature "
        "model.",
    ),
    RunEntry(
        "reproduce",
        "layered",
        "hioc.experiments.layered",
        "Paper 001's Table 1: graph paths + waypoint inverse LQR on withheld and random arm scenes.",
    ),
    RunEntry(
        "show",
        "arm-scene",
        "hioc.showcase.arm_scene",
        "A 7-DOF arm (WAM or Panda) in a random task scene, with a start-to-goal trajectory, in 3-D.",
    ),
    RunEntry(
        "show",
        "roadmap-2d",
        "hioc.showcase.roadmap_2d",
        "The joint-space roadmap and the projection of a demonstration in 2-D (Figs. 2 and 3 of "
        "paper 002).",
    ),
    RunEntry(
        "bench",
        "mdp",
        "hioc.bench.mdp",
        "Speed of maximum causal entropy inference on stochastic gridworlds, against imitation's "
        "MCE IRL.",
    ),
    RunEntry(
        "bench",
        "planning",
        "hioc.bench.planning",
        "Speed of the inference engine on a paper-sized joint-space graph, against plain numpy.",
    ),
    RunEntry(
        "bench",
        "arm-features",
        "hioc.bench.arm_features",
        "All arm features for a 210,000-configuration graph (paper 002's M), per arm, against "
        "the numpy backend.",
    ),
    RunEntry(
        "bench",
        "trajopt",
        "hioc.bench.trajopt",
        "One LTO and one CHOMP iteration, 7-DOF, 100 waypoints, against one feature evaluation.",
    ),
    RunEntry(
        "bench",
        "roadmap",
        "hioc.bench.roadmap",
        "The paper's 7-D joint-space roadmap (002, Sec. 4.2: M = 210,000, k = 15, m = 21) and "
        "the projection of a demonstration.",
    ),
    RunEntry(
        "bench",
        "undecided",
        "hioc.bench.undecided",
        "Soft values where the sweeps stall undecided (issue 9): a 7-D k-NN roadmap with rho near "
        "one.",
    ),
    RunEntry(
        "bench",
        "manipulation",
        "hioc.bench.manipulation",
        "One MaxEnt gradient over 35 arm scenes of 210,000 nodes (paper 002, Eq. 4), against 35 "
        "single-scene gradients.",
    ),
    RunEntry(
        "bench",
        "gibbs",
        "hioc.bench.gibbs",
        "One Gibbs / IOHC NLL + gradient (paper 000, Eq. 3) at the taxi scale of Table 1, against "
        "one Dijkstra per action.",
    ),
    RunEntry(
        "bench",
        "roads",
        "hioc.bench.roads",
        "One IOHC NLL + gradient over all training turns on a city-sized road network, against "
        "one Dijkstra per destination.",
    ),
    RunEntry(
        "bench",
        "lqr",
        "hioc.bench.lqr",
        "One soft Riccati pass (7 joints, T = 200) and 1,000 sampled trajectories, against plain "
        "numpy.",
    ),
    RunEntry(
        "bench",
        "parallel",
        "hioc.bench.parallel",
        "Throughput of a many-group MaxEnt objective on 2 local workers (a process pool, a Dask "
        "LocalCluster) against one process, the ceiling of two processes at once, and the "
        "per-evaluation overhead.",
        requires=("distributed",),
    ),
    RunEntry(
        "bench",
        "parallel-scenes",
        "hioc.bench.parallel_scenes",
        "A simulated 100-scene manipulation fit (small graphs) on a Dask LocalCluster, one worker "
        "killed and restarted during it, against the serial fit.",
        requires=("distributed",),
    ),
)


def entries(command: str | None = None, *, listed_only: bool = False) -> list[RunEntry]:
    """The registered runnables of ``command`` (all commands when None), sorted by name."""
    if command is not None and command not in COMMANDS:
        raise HiocError(f"no command {command!r}; choose one of: {', '.join(COMMANDS)}.")
    out = [
        e
        for e in REGISTRY
        if (command is None or e.command == command) and (e.listed or not listed_only)
    ]
    return sorted(out, key=lambda e: (e.command, e.name))


def entry(command: str, name: str) -> RunEntry:
    """The entry ``hioc COMMAND NAME`` runs.

    Raises
    ------
    HiocError
        When ``command`` has no ``name``; the message lists the names it has.
    """
    for e in entries(command):
        if e.name == name:
            return e
    listing = ", ".join(e.name for e in entries(command, listed_only=True)) or "none"
    raise HiocError(f"'hioc {command}' has no {name!r}; choose one of: {listing}.")


def run(
    command: str, name: str, *, quick: bool = False, progress: bool = False, **overrides: Any
) -> RunResult:
    """Run ``hioc COMMAND NAME`` in-process and return its result (nothing written).

    Parameters
    ----------
    command, name : str
        As on the command line, e.g. ``run("bench", "roads", quick=True)``.
    quick : bool
        Start from ``Config.quick()``.
    progress : bool
        Progress bars on a terminal.
    **overrides
        ``Config`` fields to change (e.g. ``seed=3``).
    """
    module = entry(command, name).load()
    config = make_config(module.Config, quick=quick, **overrides)
    return module.run(config, progress=progress)
