"""``flowviz bench grid|model|app|sim|load|shutdown|extract --json``: medians with a
side-by-side reference and ratio; ``load`` is the server under load (``app.bench_load``);
``shutdown`` is Ctrl-C with a page's long-polls open (``app.bench_shutdown``); ``extract``
is the recursive extraction's mover recall and precision over a sequence
(``flowviz bench extract --seq 09 --frames A:B:STEP --modality grid|camera --flow SRC``,
flowcore.bench.extract; ``--flow`` repeatable or comma-separated, default every source
of the modality, gt being the upper bound).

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
    "train": "flowcore.bench.train",
    "app": "app.bench",
    "load": "app.bench_load",
    "shutdown": "app.bench_shutdown",
    "extract": "flowcore.bench.extract",
}
# flow sources of ``bench extract``; "teacher" (DESIGN.md) is not offered: no teacher flow
# source exists in flowcore yet (docs/extract.md)
EXTRACT_FLOWS = ("gt", "dis", "farneback", "model", "teacher")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=sorted(BENCHES), help="what to time")
    p.add_argument(
        "--repeats", type=int, default=None, help="timed repetitions (default per benchmark)"
    )
    p.add_argument(
        "--clients", type=int, default=None, help="load: viser websocket clients (default 8)"
    )
    p.add_argument("--requests", type=int, default=None, help="load: REST requests (default 200)")
    p.add_argument(
        "--only",
        choices=("configs", "runtimes", "runtimes-no-compile"),
        default=None,
        help="model: only the Table I networks (configs), only the runtime table, or the "
        "runtime table without torch.compile (minutes of compilation)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    a = p.add_argument_group("app (the browser part: Chromium, app.bench_browser)")
    a.add_argument(
        "--no-browser", action="store_true", help="app: skip the browser-measured switches"
    )
    a.add_argument(
        "--browser-frames",
        type=int,
        default=None,
        help="app: uncached (then cached) switches per browser run (default 4)",
    )
    a.add_argument(
        "--reference-page",
        default=None,
        help="app: a folder with another version of the page (e.g. the main branch's "
        "static/), measured beside this one in the same run, with the ratios",
    )
    g = p.add_argument_group("extract")
    g.add_argument("--seq", default=None, help="extract: sequence id (twin NN when no --data)")
    g.add_argument("--data", default=None, help="extract: KITTI root (needs ground truth)")
    g.add_argument(
        "--frames", default=None, help="extract: A:B:STEP, B included (frame I = pair (I-1, I))"
    )
    g.add_argument("--modality", choices=("grid", "camera"), default="grid")
    g.add_argument(
        "--flow",
        action="append",
        default=None,
        help=f"extract: flow source(s) of {', '.join(EXTRACT_FLOWS)} (repeatable or "
        "comma-separated; default all)",
    )
    g.add_argument("--depth", type=int, default=6, help="extract: levels incl. ego (default 6)")
    g.add_argument(
        "--min-gt",
        type=int,
        default=None,
        help="extract: smallest mover counted (20 cells, 100 px)",
    )
    g.add_argument("--mode", choices=("adaptive", "fixed"), default="adaptive")
    g.add_argument("--scheme", choices=("sequential", "multi"), default="sequential")
    g.add_argument("--cells", choices=("obstacles", "occupied"), default="obstacles")
    g.add_argument("--extent", type=float, default=60.0, help="extract: grid side m (60)")
    g.add_argument("--cell", type=float, default=0.15, help="extract: cell size m (0.15)")


def run(args: argparse.Namespace) -> int:
    from flowcore.errors import FlowvizError

    if args.name == "extract":
        return _run_extract(args)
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
    app_only = (args.no_browser, args.browser_frames is not None, args.reference_page is not None)
    if args.name == "app":
        kwargs["browser"] = not args.no_browser
        if args.browser_frames is not None:
            kwargs["browser_frames"] = args.browser_frames
        if args.reference_page is not None:
            kwargs["reference_page"] = args.reference_page
    elif any(app_only):
        raise FlowvizError(
            f"--no-browser, --browser-frames and --reference-page apply to bench app only, "
            f"not {args.name}"
        )
    if args.only is not None:
        if args.name != "model":
            raise FlowvizError(f"--only applies to bench model only, not {args.name}")
        kwargs["only"] = args.only
    from flowcore.bench.env import with_environment

    result = with_environment(mod.run(**kwargs))
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))
    sys.stdout.flush()
    return 0


def _run_extract(args: argparse.Namespace) -> int:
    from flowcore.bench.extract import parse_frames, run_extract_bench
    from flowcore.errors import FlowvizError

    if args.seq is None or args.frames is None:
        raise FlowvizError("bench extract needs --seq and --frames A:B:STEP")
    flows = [f for item in (args.flow or [",".join(EXTRACT_FLOWS)]) for f in item.split(",") if f]
    for f in flows:
        if f not in EXTRACT_FLOWS:
            raise FlowvizError(f"--flow {f!r}: choose {', '.join(EXTRACT_FLOWS)}")
    result = run_extract_bench(
        args.seq,
        parse_frames(args.frames),
        modality=args.modality,
        sources=list(dict.fromkeys(flows)),
        data=args.data,
        depth=args.depth,
        mode=args.mode,
        scheme=args.scheme,
        min_gt=args.min_gt,
        cells=args.cells,
        extent_m=args.extent,
        cell_m=args.cell,
    )
    if args.json:
        print(json.dumps(result))
    else:
        for src, row in result["rows"].items():
            print(
                f"{src}: recall@0.5 {row['recall_at_0.5']}, precision@0.5 "
                f"{row['precision_at_0.5']}, ego IoU {row['ego_iou_mean']}, "
                f"{row['ms_per_frame']:.0f} ms/frame"
            )
    sys.stdout.flush()
    return 0
