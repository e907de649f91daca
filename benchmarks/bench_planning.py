"""Engine benchmark on paper 002's joint-space graph; prints one JSON line per measured step.

    python benchmarks/bench_planning.py                 # M = 210,000 nodes, k = 15 (the paper's size)
    python benchmarks/bench_planning.py --nodes 20000 --k 10

Same as ``hioc bench planning --json``; see hioc.bench.planning for what is measured.
"""

from __future__ import annotations

import argparse
import json

from hioc.bench.planning import Config, run
from hioc.experiments._base import to_jsonable

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=Config.nodes)
    parser.add_argument("--k", type=int, default=Config.k)
    parser.add_argument("--repeats", type=int, default=Config.repeats)
    parser.add_argument("--no-naive", action="store_true", help="skip the numpy baselines")
    args = parser.parse_args()
    result = run(
        Config(nodes=args.nodes, k=args.k, repeats=args.repeats, naive=not args.no_naive),
        progress=False,
    )
    for row in result.rows:
        print(json.dumps(row, default=to_jsonable), flush=True)
