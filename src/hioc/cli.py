"""The ``hioc`` command line: a thin layer over the experiment, showcase and benchmark modules.

    hioc demo                       the 2-D navigation demo of MaxEnt IOC
    hioc reproduce NAME             a table or figure of the papers   (hioc reproduce --list)
    hioc show NAME                  a picture of a world or a graph   (hioc show --list)
    hioc bench NAME                 a speed / scale measurement       (hioc bench --list)

Every command takes ``--out DIR``, ``--seed N``, ``--quick`` and ``--json`` with the same meaning, plus
one ``--field-name VALUE`` option per field of the module's ``Config`` (see
:mod:`hioc.experiments._base`). The library never imports this module.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import pkgutil
import sys
import types
import typing
from pathlib import Path
from typing import Any

from hioc import __version__
from hioc.errors import HiocError
from hioc.experiments._base import to_jsonable

_PACKAGES = {
    "reproduce": "hioc.experiments",
    "show": "hioc.showcase",
    "bench": "hioc.bench",
}
_COMMON = ("out", "quick", "json")


def available(command: str, *, hidden: bool = False) -> dict[str, str]:
    """Names offered by ``command`` and their one-line descriptions (``hidden``: with the demo)."""
    package = importlib.import_module(_PACKAGES[command])
    names = {}
    for info in pkgutil.iter_modules(package.__path__):
        if info.name.startswith("_") or (not hidden and info.name == "demo"):
            continue
        try:
            module = importlib.import_module(f"{package.__name__}.{info.name}")
        except ImportError as exc:  # an optional extra is missing: still list it
            names[info.name.replace("_", "-")] = f"(unavailable: {exc})"
            continue
        doc = (module.__doc__ or "").strip().splitlines()
        names[info.name.replace("_", "-")] = doc[0] if doc else ""
    return names


def _load(command: str, name: str) -> types.ModuleType:
    module_name = name.replace("-", "_")
    package = importlib.import_module(_PACKAGES[command])
    names = {info.name for info in pkgutil.iter_modules(package.__path__)}
    if module_name.startswith("_") or module_name not in names:
        listing = ", ".join(sorted(available(command))) or "none"
        raise HiocError(f"'hioc {command}' has no {name!r}; choose one of: {listing}.")
    return importlib.import_module(f"{_PACKAGES[command]}.{module_name}")  # only the one asked for


def _field_type(tp: Any) -> Any:
    """The converter for a Config field annotation (``X | None`` converts with X)."""
    args = typing.get_args(tp)
    if args:
        tp = next(a for a in args if a is not type(None))
    return tp


def _config_parser(command: str, name: str, config_cls: type) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"hioc {command} {name}")
    parser.add_argument("--out", type=Path, default=Path("out") / name, help="output folder")
    parser.add_argument("--quick", action="store_true", help="the small configuration CI runs")
    parser.add_argument("--json", action="store_true", help="print the results as JSON only")
    hints = typing.get_type_hints(config_cls)
    for f in dataclasses.fields(config_cls):
        if f.name in ("quick", "json", "out"):
            continue
        tp = _field_type(hints.get(f.name, f.type))
        flag = "--" + f.name.replace("_", "-")
        if tp is bool:
            parser.add_argument(
                flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None
            )
        else:
            parser.add_argument(flag, dest=f.name, type=tp, default=None, metavar=f.name.upper())
    return parser


def _run(command: str, name: str, argv: list[str]) -> int:
    module = _load(command, name)
    config_cls = module.Config
    args = _config_parser(command, name, config_cls).parse_args(argv)
    config = config_cls.quick() if args.quick else config_cls()
    overrides = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(config_cls)
        if f.name not in _COMMON and getattr(args, f.name, None) is not None
    }
    config = dataclasses.replace(config, **overrides)
    result = module.run(config, progress=not args.json)
    paths = result.write(args.out)
    if args.json:
        payload = result.to_dict()
        payload.setdefault("files", [str(p) for p in paths])
        print(json.dumps(payload, indent=2, default=to_jsonable))
    else:
        print(result.to_markdown())
        print("\nwrote:\n" + "\n".join(f"  {p}" for p in paths))
    return 0


def _list(command: str) -> int:
    for name, doc in sorted(available(command).items()):
        print(f"{name:<20} {doc}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hioc`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(
        prog="hioc",
        description="Inverse optimal control on graphs: fit, predict, and reproduce the papers.",
        epilog="Run 'hioc COMMAND --list' to see the names, 'hioc COMMAND NAME --help' for options.",
    )
    parser.add_argument("--version", action="version", version=f"hioc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser(
        "demo", help="2-D navigation demo of MaxEnt IOC (about a minute)", add_help=False
    )
    for command, what in (
        ("reproduce", "reproduce a table or figure of the papers"),
        ("show", "draw a world, a graph or a trajectory"),
        ("bench", "measure speed and scale"),
    ):
        p = sub.add_parser(command, help=what, add_help=False)
        p.add_argument("name", nargs="?")
        p.add_argument("--list", action="store_true")
    args, rest = parser.parse_known_args(argv)
    try:
        if args.command is None:
            parser.print_help()
            return 0
        if args.command == "demo":
            return _run("reproduce", "demo", rest)
        if args.list or args.name is None:
            if args.name is None and not args.list and any(a in ("-h", "--help") for a in rest):
                print(
                    f"usage: hioc {args.command} NAME [options]   (names: hioc {args.command} --list)"
                )
                return 0
            return _list(args.command)
        return _run(args.command, args.name, rest)
    except HiocError as exc:
        print(f"hioc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
