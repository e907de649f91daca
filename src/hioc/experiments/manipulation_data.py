"""The data of the manipulation experiments: simulated demonstrations and scene graphs, cached.

:func:`make_demonstrations` draws a task's learning scenes and one demonstration in each (kept in
a folder by a digest of everything they are drawn from); :func:`build_scene_graphs` builds every
scene's roadmap, features and projected demonstration (:func:`hioc.worlds.arm.learning.scene_graph`).
Both run their scenes on an executor when given one, with the results of the serial loop
(docs/distributed.md). Used by ``hioc reproduce manipulation``, ``manipulation-heldout`` and
``layered``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from hioc._progress import progress_bar
from hioc.errors import HiocError
from hioc.estimators.manipulation import SceneGraph
from hioc.parallel import map_in_order
from hioc.worlds.arm import TaskScene
from hioc.worlds.arm.demonstrators import (
    USERS,
    ArmDemonstration,
    demonstrate_from,
    demonstration_draws,
)
from hioc.worlds.arm.learning import check_demonstration, scene_graph, skip_scene_graph
from hioc.worlds.arm.learning_scenes import make_learning_scene

__all__ = ["build_scene_graphs", "make_demonstrations"]


def make_demonstrations(
    task: str,
    n_scenes: int,
    rng: np.random.Generator,
    *,
    demo_iter: int = 80,
    progress: bool = False,
    folder: Path | None = None,
    executor: Any = None,
) -> tuple[list[TaskScene], list[ArmDemonstration]]:
    """``n_scenes`` learning scenes of ``task`` and one demonstration in each.

    The users take turns (scene ``i`` is demonstrated by ``USERS[i % 4]``); scenes and
    demonstrations are drawn from ``rng`` in that order. With ``folder``, the result is kept there
    (a pickle named by a digest of the task, ``n_scenes``, ``demo_iter``, the state of ``rng`` and
    the source of the scene and demonstrator modules); a later call with the same inputs reopens
    it and moves ``rng`` on as the drawing did, so everything drawn afterwards is the same.
    With an ``executor``, the demonstrations' optimisations run there, one task a scene, on draws
    taken from ``rng`` here in turn (:func:`~hioc.worlds.arm.demonstrators.demonstration_draws`):
    the same demonstrations as without it.
    """
    key = _demos_key(task, n_scenes, demo_iter, rng) if folder is not None else ""
    if folder is not None:
        kept = Path(folder) / f"demonstrations-{task}-{key[:16]}.pkl"
        if kept.exists():
            with kept.open("rb") as fh:
                record = pickle.load(fh)  # written by this function
            if record.get("key") == key:
                rng.bit_generator.state = record["rng_after"]
                return record["scenes"], record["demos"]
    scenes = [make_learning_scene(task, rng=rng) for _ in range(n_scenes)]
    # The random draws here in turn, the optimisations anywhere (the same as demonstrate in turn).
    users = [USERS[i % len(USERS)] for i in range(n_scenes)]
    calls = [(ts, u, demonstration_draws(ts, u, rng), demo_iter)
             for ts, u in zip(scenes, users, strict=True)]  # fmt: skip
    with progress_bar(total=n_scenes, desc=f"{task}: demonstrations", enabled=progress) as bar:
        made = map_in_order(_demonstrate, calls, executor, done=lambda: bar.update(1))
    # A worker recorded each in a copy of its scene: tie it to the scene itself.
    demos = [ArmDemonstration(ts, d.q, d.user) for ts, d in zip(scenes, made, strict=True)]
    if folder is not None:
        Path(folder).mkdir(parents=True, exist_ok=True)
        record = {"key": key, "rng_after": rng.bit_generator.state, "scenes": scenes,
                  "demos": demos}  # fmt: skip
        tmp = kept.with_suffix(f".tmp{os.getpid()}")
        with tmp.open("wb") as fh:
            pickle.dump(record, fh)
        tmp.replace(kept)
    return scenes, demos


def _demonstrate(ts: TaskScene, user: Any, draws: Any, demo_iter: int) -> ArmDemonstration:
    return demonstrate_from(ts, user, draws, max_iter=demo_iter)


def _demos_key(task: str, n_scenes: int, demo_iter: int, rng: np.random.Generator) -> str:
    """A digest of everything :func:`make_demonstrations` draws from, its code included."""
    from hioc.worlds.arm import (
        demonstrators,
        distance,
        kinematics,
        learning_scenes,
        robots,
        scene,
        tasks,
    )

    h = hashlib.sha256()
    for module in (demonstrators, distance, kinematics, learning_scenes, robots, scene, tasks):
        h.update(Path(module.__file__).read_bytes())
    h.update(
        json.dumps([task, n_scenes, demo_iter, rng.bit_generator.state], default=repr).encode()
    )
    return h.hexdigest()


def build_scene_graphs(
    task: str,
    scenes: list[TaskScene],
    demos: list[ArmDemonstration] | None,
    root: Path,
    rng: np.random.Generator,
    *,
    n_nodes: int,
    k: int,
    knn_eps: float = 0.0,
    progress: bool = False,
    prefix: str = "scene",
    cache: bool = False,
    executor: Any = None,
) -> list[SceneGraph]:
    """Every scene's graph (:func:`~hioc.worlds.arm.learning.scene_graph`) under ``root / task``.

    ``demos[i]`` (when given) is projected onto scene ``i``'s graph; scene ``i`` goes to the
    folder ``f"{prefix}{i:03d}"``. ``cache=True`` reuses a folder an earlier call built from the
    same inputs and random state (``scene_graph(..., cache=True)``).

    With an ``executor`` (any ``concurrent.futures.Executor`` whose workers see ``root``) the
    scenes are built there, one task a scene: each task gets a copy of ``rng`` as it stands before
    its scene, and this process moves ``rng`` on past the scene's nodes
    (:func:`~hioc.worlds.arm.learning.skip_scene_graph`). The graphs, and ``rng`` afterwards, are
    then those of the serial build, bit for bit.
    """
    sizes = {"n_nodes": n_nodes, "k": k, "knn_eps": knn_eps}
    tag = "" if prefix == "scene" else prefix
    jobs = [
        (ts, [] if demos is None else [demos[i]], root / task / f"{prefix}{i:03d}",
         f"{task}-{tag}{i}")
        for i, ts in enumerate(scenes)
    ]  # fmt: skip
    with progress_bar(total=len(scenes), desc=f"{task}: scene graphs", enabled=progress) as bar:
        if executor is None:
            graphs = []
            for ts, shown, folder, name in jobs:
                graphs.append(scene_graph(ts, shown, folder, rng=rng, name=name, cache=cache,
                                          **sizes))  # fmt: skip
                bar.update(1)
            return graphs
        calls, states = [], []
        for ts, shown, folder, name in jobs:
            for j, d in enumerate(shown):  # here: a worker gets copies of the scene and demos
                check_demonstration(d, ts, j)
            calls.append((ts, shown, str(folder), copy.deepcopy(rng), name, cache, sizes))
            skip_scene_graph(ts, rng=rng, **sizes)
            states.append(rng.bit_generator.state)
        built = map_in_order(_build_scene, calls, executor, done=lambda: bar.update(1))
    for state, after, (_, _, folder, _) in zip(states, built, jobs, strict=True):
        if after != state:
            raise HiocError(
                f"the scene graph in {folder} was drawn from another random state than the serial "
                "build would use (skip_scene_graph and scene_graph disagree); build without an "
                "executor."
            )
    return [SceneGraph.open(folder) for _, _, folder, _ in jobs]


def _build_scene(
    ts: TaskScene, shown: list, folder: str, rng: np.random.Generator, name: str, cache: bool,
    sizes: dict[str, Any],
) -> dict[str, Any]:  # fmt: skip
    """One scene graph built on a worker; returns the state ``rng`` was left in.

    The demonstrations were checked against ``ts`` by the caller; they arrive here with copies of
    it (the executor serialises every argument apart), so they are tied to this copy again."""
    shown = [ArmDemonstration(ts, d.q, d.user) for d in shown]
    scene_graph(ts, shown, folder, rng=rng, name=name, cache=cache, **sizes)
    return rng.bit_generator.state
