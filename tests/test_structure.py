"""Issue 8's structural bars, checked on the source tree: no module over 600 lines, and no
module reaching into another's private names (``from hioc.x import _name`` or ``alias._name``
for an imported hioc module, class or function)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import hioc

SRC = Path(hioc.__file__).parent
MODULES = sorted(SRC.rglob("*.py"))
MAX_LINES = 600  # "no module over ~600 lines" (issue 8; the before-stop review flags more than 600)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_reaches(source: str) -> list[tuple[int, str]]:
    """``(line, what)`` for every use of another hioc module's private name in ``source``."""
    tree = ast.parse(source)
    hioc_names: set[str] = set()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hioc"):
            for alias in node.names:
                if _private(alias.name):
                    found.append((node.lineno, f"from {node.module} import {alias.name}"))
                hioc_names.add(alias.asname or alias.name)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("hioc"):
                    hioc_names.add(alias.asname or alias.name.split(".")[0])
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and _private(node.attr)
                and isinstance(node.value, ast.Name) and node.value.id in hioc_names):  # fmt: skip
            found.append((node.lineno, f"{node.value.id}.{node.attr}"))
    return found


def test_the_check_finds_both_kinds_of_private_reach():
    source = "from hioc.planning import kernels as K\nfrom hioc.graph import _as_float_array\nK._threaded\n"
    assert [what for _, what in private_reaches(source)] == [
        "from hioc.graph import _as_float_array",
        "K._threaded",
    ]
    assert private_reaches("import numpy as np\nnp._core\nfrom hioc.graph import Graph\n") == []


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(SRC)))
def test_no_module_is_long_or_reaches_into_private_names(path):
    text = path.read_text()
    assert text.count("\n") <= MAX_LINES, f"{path.name}: {text.count(chr(10))} lines, split it"
    assert private_reaches(text) == []
