"""The ``hioc`` command line: a thin layer over :mod:`hioc.runs` (the registry and its protocol).

    hioc demo                       the 2-D navigation demo of MaxEnt IOC
    hioc reproduce NAME             a table or figure of the papers   (hioc reproduce --list)
    hioc show NAME                  a picture of a world or a graph   (hioc show --list)
    hioc bench NAME                 a speed / scale measurement       (hioc bench --list)

Every command takes ``--out DIR``, ``--seed N``, ``--quick`` and ``--json`` with the same meaning, plus
one ``--field-name VALUE`` option per field of the module's ``Config`` (see
:mod:`hioc.runs.protocol`). The library never imports this module.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import typing
from pathlib import Path
from typing import Any

from hioc import __version__
from hioc.errors import HiocError
from hioc.runs import registry
from hioc.runs.protocol import config_field_help, make_config, to_jsonable


def _field_type(tp: Any) -> Any:
    """The converter for a Config field annotation (``X | None`` converts with X)."""
    args = typing.get_args(tp)
    if args:
        tp = next(a for a in args if a is not type(None))
    return tp


def _config_parser(command: str, name: str, config_cls: type) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"hioc {command} {name}")
    common = parser.add_argument_group("options of every command")
    common.add_argument(
        "--out", type=Path, default=Path("out") / name, help="output folder (default: out/NAME)"
    )
    common.add_argument("--seed", type=int, default=None, help="random seed (default: 0)")
    common.add_argument("--quick", action="store_true", help="the small configuration CI runs")
    common.add_argument("--json", action="store_true", help="print the results as JSON only")
    own = parser.add_argument_group(f"options of {name} (fields of its Config)")
    hints = typing.get_type_hints(config_cls)
    described = config_field_help(config_cls)
    defaults, quick = config_cls(), config_cls.quick()
    for f in dataclasses.fields(config_cls):
        if f.name == "seed":
            continue
        tp = _field_type(hints.get(f.name, f.type))
        flag = "--" + f.name.replace("_", "-")
        default, small = getattr(defaults, f.name), getattr(quick, f.name)
        what = described.get(f.name, "")
        what += f" (default: {default}" + ("" if small == default else f"; --quick: {small}") + ")"
        what = what.strip().replace("%", "%%")
        if tp is bool:
            own.add_argument(
                flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None, help=what
            )
        else:
            own.add_argument(
                flag, dest=f.name, type=tp, default=None, metavar=f.name.upper(), help=what
            )
    return parser


def _run(command: str, name: str, argv: list[str]) -> int:
    module = registry.entry(command, name).load()
    config_cls = module.Config
    args = _config_parser(command, name, config_cls).parse_args(argv)
    fields = {f.name for f in dataclasses.fields(config_cls)}
    config = make_config(
        config_cls, quick=args.quick, **{k: v for k, v in vars(args).items() if k in fields}
    )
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
    for e in registry.entries(command, listed_only=True):
        print(f"{e.name:<20} {e.description}")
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
    sub.add_parser("demo", help="2-D navigation demo of MaxEnt IOC (seconds)", add_help=False)
    for command, what in registry.COMMANDS.items():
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
