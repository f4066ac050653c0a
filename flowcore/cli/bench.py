"""``flowviz bench grid|model|app|sim --json``: medians with a side-by-side reference and ratio.

Each benchmark is a module ``flowcore.bench.<name>`` (``app.bench`` for the app) with
``run(*, repeats: int) -> dict``; the dict is printed as one JSON object with ``--json``,
else as indented text.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

BENCHES = {
    "grid": "flowcore.bench.grid",
    "model": "flowcore.bench.model",
    "sim": "flowcore.bench.sim",
    "app": "app.bench",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=sorted(BENCHES), help="what to time")
    p.add_argument(
        "--repeats", type=int, default=None, help="timed repetitions (default per benchmark)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    mod = importlib.import_module(BENCHES[args.name])
    kwargs = {} if args.repeats is None else {"repeats": args.repeats}
    result = mod.run(**kwargs)
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))
    sys.stdout.flush()
    return 0
