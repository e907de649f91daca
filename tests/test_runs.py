"""The run registry: every registered name of ``hioc reproduce | show | bench`` runs its quick config.

So that no experiment, picture or benchmark can break unnoticed; and the protocol itself: the
registry agrees with the modules, options mean the same everywhere, and writing the results never
leaves a half-written output folder.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hioc.errors import HiocError, InvalidParameterError
from hioc.runs import registry
from hioc.runs.protocol import RunResult, make_config

ENTRIES = registry.entries()


def _id(e: registry.RunEntry) -> str:
    return f"{e.command}-{e.name}"


def test_registry_names_are_unique_and_cover_the_commands():
    keys = [(e.command, e.name) for e in ENTRIES]
    assert len(keys) == len(set(keys))
    assert {e.command for e in ENTRIES} == set(registry.COMMANDS)
    assert all(e.name == e.name.lower() and "_" not in e.name for e in ENTRIES)


def test_listing_imports_no_run_module():
    # The registry is data: naming the runnables imports none of them (a fresh interpreter, since
    # other tests import the modules).
    code = (
        "import sys; from hioc.runs import registry; names = [e.name for e in registry.entries()]; "
        "print([m for m in sys.modules if m.startswith(('hioc.bench.', 'hioc.experiments.', "
        "'hioc.showcase.'))], len(names))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[]", str(len(ENTRIES))]


@pytest.mark.parametrize("entry", ENTRIES, ids=_id)
def test_module_follows_the_protocol(entry):
    module = importlib.import_module(entry.module)
    doc = (module.__doc__ or "").strip().splitlines()
    assert doc and doc[0] == entry.description, "the registry repeats the docstring's first line"
    config_cls = module.Config
    assert dataclasses.is_dataclass(config_cls) and config_cls.__dataclass_params__.frozen
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    assert "seed" in fields and config_cls().seed == 0
    for f in fields.values():
        assert f.default is not dataclasses.MISSING, f"{f.name} needs a default"
    assert not {"out", "quick", "json"} & set(fields), "these are options of every command"
    assert isinstance(config_cls.quick(), config_cls)
    assert callable(module.run)


@pytest.mark.parametrize("entry", ENTRIES, ids=_id)
def test_quick_config_runs_and_writes(entry, quick_written):
    for module in entry.requires:  # an optional extra (CI installs it; `hioc[test]` does not)
        pytest.importorskip(module, reason=f"{entry.name} needs the optional {module}")
    result, out, paths = quick_written(entry.command, entry.name)  # result.write(out), out new
    assert isinstance(result, RunResult)
    assert paths[0].name == "results.json" and paths[1].name == "results.md"
    assert all(p.parent == out and p.stat().st_size > 0 for p in paths)
    data = json.loads(paths[0].read_text())
    assert data["config"] == json.loads(json.dumps(dataclasses.asdict(result.config), default=str))
    # Nothing but the results in the parent folder: the staging folder is gone.
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"]


def test_make_config_refuses_unknown_fields():
    from hioc.experiments import demo

    assert make_config(demo.Config, quick=True, seed=None) == demo.Config.quick()
    assert make_config(demo.Config, seed=4).seed == 4
    with pytest.raises(InvalidParameterError, match="has no field 'sede'; choose from"):
        make_config(demo.Config, sede=4)


def test_unknown_name_lists_the_names():
    with pytest.raises(HiocError, match="'hioc bench' has no 'nope'; choose one of: .*roads"):
        registry.entry("bench", "nope")


@dataclasses.dataclass
class _Failing(RunResult):
    """A result whose figure fails half-way through writing."""

    config: dict = dataclasses.field(default_factory=dict)
    fail: bool = True

    def to_dict(self):
        return {"config": self.config, "value": 2 if self.fail else 1}

    def to_markdown(self):
        return "# two"

    def figures(self, out_dir: Path) -> list[Path]:
        path = out_dir / "figure.png"
        path.write_bytes(b"half a picture")
        if self.fail:
            raise RuntimeError("the figure failed")
        return [path]


def test_a_failed_write_leaves_the_output_folder_as_it_was(tmp_path):
    out = tmp_path / "out"
    _Failing(fail=False).write(out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(RuntimeError, match="the figure failed"):
        _Failing(fail=True).write(out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left
    # A fresh folder that fails is never created.
    with pytest.raises(RuntimeError):
        _Failing(fail=True).write(tmp_path / "new")
    assert not (tmp_path / "new").exists()


def test_write_refuses_a_file_as_the_output_folder(tmp_path):
    target = tmp_path / "results"
    target.write_text("not a folder")
    with pytest.raises(HiocError, match="is a file; give a folder"):
        _Failing(fail=False).write(target)


@dataclasses.dataclass(frozen=True)
class _Documented:
    """A config.

    Attributes
    ----------
    n_nodes : int
        Nodes of the graph,
        over two lines.
    seed : int
    tol : float
        Tolerance.
    lower, upper : float
        The range, shared.

    Notes
    -----
    n_nodes : not a field entry
    """

    n_nodes: int = 3
    seed: int = 0
    tol: float = 0.1
    other: int = 1
    lower: float = 0.0
    upper: float = 1.0


def test_config_field_help_reads_the_attributes_section():
    from hioc.runs.protocol import config_field_help

    assert config_field_help(_Documented) == {
        "n_nodes": "Nodes of the graph, over two lines.",
        "seed": "",
        "tol": "Tolerance.",
        "lower": "The range, shared.",
        "upper": "The range, shared.",
    }
