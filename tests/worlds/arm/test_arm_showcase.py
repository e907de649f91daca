"""``hioc show arm-scene``: the protocol of hioc.runs.protocol and the files it writes."""

from __future__ import annotations

import dataclasses
import json

import pytest

from hioc.errors import InvalidParameterError
from hioc.runs.protocol import RunResult
from hioc.showcase import arm_scene


def test_config_protocol():
    cfg = arm_scene.Config()
    assert dataclasses.is_dataclass(cfg) and cfg.seed == 0
    assert all(f.default is not dataclasses.MISSING for f in dataclasses.fields(cfg))
    assert isinstance(arm_scene.Config.quick(), arm_scene.Config)
    assert arm_scene.__doc__.splitlines()[0]


@pytest.mark.parametrize(("arm", "task"), [("wam", "laptop"), ("panda", "approach_left")])
def test_run_writes_json_markdown_and_png(tmp_path, arm, task):
    cfg = dataclasses.replace(arm_scene.Config.quick(), arm=arm, task=task)
    result = arm_scene.run(cfg, progress=False)
    assert isinstance(result, RunResult)
    paths = result.write(tmp_path)
    names = sorted(p.name for p in paths)
    assert names == ["arm_scene.png", "results.json", "results.md"]
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["task"] == task and len(data["trajectory"]) == cfg.n_points
    assert "human demos (paper)" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "arm_scene.png").read_bytes()[:4] == b"\x89PNG"
    m = result.metrics
    assert 0 <= m.in_collision_pct <= 100 and m.success == (m.collision_free and m.completes_task)


def test_run_rejects_unknown_task():
    with pytest.raises(InvalidParameterError, match="'task' parameter of arm-scene"):
        arm_scene.run(arm_scene.Config(task="fly"))


@pytest.mark.parametrize(
    ("config", "match"),
    [
        # Before: raw numpy "expected non-negative integer" / SeedSequence TypeError.
        (arm_scene.Config(seed=-1), r"'seed' parameter of arm-scene must be an int in \[0, inf\)"),
        (arm_scene.Config(seed=1.5), r"'seed' parameter of arm-scene .* Got 1\.5 instead"),
        ("laptop", r"'config' parameter of arm-scene must be an arm_scene\.Config or None"),
    ],
)
def test_run_rejects_bad_seed_and_config(config, match):
    with pytest.raises(InvalidParameterError, match=match):
        arm_scene.run(config)


@pytest.mark.parametrize("task", ["laptop", "approach_left", "move_can"])
def test_boxes_numbered_from_one_and_the_approach_note(task):
    result = arm_scene.run(dataclasses.replace(arm_scene.Config.quick(), task=task))
    boxes = [o.name for o in result.task_scene.scene.objects if o.name.startswith("box")]
    assert boxes == [f"box {k}" for k in range(1, len(boxes) + 1)]
    md = result.to_markdown()
    # Where side numbers are shown, say that 'completes task' counts only the last 25%.
    assert ("only at the last 25% of the points, as paper 001" in md) == (task == "approach_left")
