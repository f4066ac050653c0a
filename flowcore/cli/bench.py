"""``flowviz bench grid|model|app|sim|load --json``: medians with a side-by-side reference
and ratio; ``load`` is the server under load (``app.bench_load``).

Each benchmark is a module ``flowcore.bench.<name>`` (``app.bench`` for the app) with
``run(*, repeats: int) -> dict``; ``load`` takes ``--clients`` and ``--requests`` instead
of ``--repeats``. The dict is printed as one JSON object with ``--json``, else as indented
text.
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
    "load": "app.bench_load",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=sorted(BENCHES), help="what to time")
    p.add_argument(
        "--repeats", type=int, default=None, help="timed repetitions (default per benchmark)"
    )
    p.add_argument(
        "--clients", type=int, default=None, help="load: viser websocket clients (default 8)"
    )
    p.add_argument("--requests", type=int, default=None, help="load: REST requests (default 200)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    from flowcore.errors import FlowvizError

    mod = importlib.import_module(BENCHES[args.name])
    if args.name == "load":
        if args.repeats is not None:
            raise FlowvizError("bench load takes --clients and --requests, not --repeats")
        kwargs = {
            k: v
            for k, v in (("clients", args.clients), ("requests", args.requests))
            if v is not None
        }
    elif args.clients is not None or args.requests is not None:
        raise FlowvizError(f"--clients and --requests apply to bench load only, not {args.name}")
    else:
        kwargs = {} if args.repeats is None else {"repeats": args.repeats}
    from flowcore.bench.env import with_environment

    result = with_environment(mod.run(**kwargs))
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))
    sys.stdout.flush()
    return 0
