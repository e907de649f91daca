"""Everything runnable: experiments (``hioc reproduce``), pictures (``hioc show``), benchmarks
(``hioc bench``), on one protocol (:mod:`hioc.runs.protocol`) and listed in one registry
(:mod:`hioc.runs.registry`)."""

from hioc.runs.protocol import RunResult, make_config, markdown_table, to_jsonable
from hioc.runs.registry import COMMANDS, REGISTRY, RunEntry, entries, entry, run

__all__ = [
    "COMMANDS",
    "REGISTRY",
    "RunEntry",
    "RunResult",
    "entries",
    "entry",
    "make_config",
    "markdown_table",
    "run",
    "to_jsonable",
]
