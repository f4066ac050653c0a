"""The ``flowviz`` command line (usage in README.md and docs/, one page per command).

Each subcommand lives in its own module under :mod:`flowcore.cli` exposing
``add_arguments(parser)`` and ``run(args) -> int``. Modules are imported lazily so that
``flowviz gridmap`` does not pay for torch or the web stack. Commands that report numbers
take ``--json`` and then print exactly one JSON object on stdout; progress goes to stderr.
Bad input exits with status 2 and a one-line message naming the file and the problem.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from flowcore.errors import FlowvizError

# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("app.cli_serve", "start the web app and the 3D viewer"),
    "simulate": (
        "flowcore.cli.simulate",
        "write a synthetic KITTI twin sequence with ground truth",
    ),
    "gridmap": ("flowcore.cli.gridmap", "turn one Velodyne .bin scan into a multi-layer grid map"),
    "train": ("flowcore.cli.train", "train the flow network (runs under torchrun for DDP)"),
    "eval": ("flowcore.cli.evaluate", "Table I metrics of a checkpoint on a sequence"),
    "eval-odometry": (
        "flowcore.cli.eval_odometry",
        "KITTI odometry metrics of two trajectory files",
    ),
    "extract": ("flowcore.cli.extract", "recursive moving-object extraction"),
    "bench": ("flowcore.cli.bench", "timings against side-by-side references"),
}


# where each command is documented, in the project's own docs (shown by ``flowviz --help``)
DOCS: dict[str, str] = {
    "serve": "docs/app.md",
    "simulate": "docs/sim.md",
    "gridmap": "docs/grid.md",
    "train": "docs/model.md, docs/results.md",
    "eval": "docs/evaluation.md, docs/metrics.md",
    "eval-odometry": "docs/metrics.md",
    "extract": "docs/extract.md, docs/camera_pipeline.md",
    "bench": "docs/results.md",
}


def _epilog() -> str:
    lines = ["documentation: README.md, and per command (`flowviz COMMAND --help` for flags):"]
    lines += [f"  {name:<14}{DOCS[name]}" for name in COMMANDS if name in DOCS]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flowviz",
        description="flowviz: self-supervised scene flow on KITTI lidar grid maps and camera "
        "images",
        epilog=_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        mod = _import(module)
        if mod is not None:
            mod.add_arguments(p)
        else:
            p.set_defaults(_missing=True)
    return parser


def _import(module: str):
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            return None  # the command's module is not part of this install
        raise


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help(sys.stderr)
        return 2
    if getattr(args, "_missing", False):
        print(f"flowviz {args.command}: not available in this build", file=sys.stderr)
        return 2
    mod = importlib.import_module(args._module)
    try:
        return int(mod.run(args) or 0)
    except FlowvizError as exc:
        print(f"flowviz {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flowviz {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
