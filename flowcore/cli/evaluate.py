"""``flowviz eval --seq 09 [--data ROOT] [--checkpoint CKPT] [--frames A:B] [--baselines] [--json]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flowcore.errors import FlowvizError


def parse_frames(text: str, n: int) -> range:
    """``A:B`` (B exclusive, clipped to the sequence), ``A:`` or ``:B``."""
    try:
        a, b = text.split(":")
        start = int(a) if a else 0
        stop = int(b) if b else n
    except ValueError:
        raise FlowvizError(f"--frames {text!r}: expected A:B") from None
    stop = min(stop, n)
    if start < 0 or stop - start < 2:
        raise FlowvizError(f"--frames {text!r}: need at least two frames within 0:{n}")
    return range(start, stop)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seq", required=True, help="sequence id (twin NN when no --data)")
    p.add_argument("--data", type=Path, default=None, help="KITTI root (odometry or tracking)")
    p.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped checkpoint")
    p.add_argument("--frames", default="0:200", help="A:B, B exclusive (default 0:200)")
    p.add_argument(
        "--baselines", action="store_true", help="add zero, DIS, Farneback, GT flow, KISS-ICP rows"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    from flowcore.eval.runner import evaluate, format_table
    from flowcore.pipeline import FlowPipeline
    from flowcore.sources import open_sequence

    seq = open_sequence(args.seq, args.data)
    frames = parse_frames(args.frames, len(seq))
    note = None
    try:
        pipeline = FlowPipeline.from_checkpoint(args.checkpoint)
    except FlowvizError as exc:
        if args.checkpoint is not None:
            raise
        pipeline = FlowPipeline.untrained()
        note = f"untrained weights ({exc})"
        print(f"flowviz eval: warning: {note}", file=sys.stderr)
    out = evaluate(seq, pipeline, frames=frames, baselines=args.baselines, progress=True)
    out.update(
        {
            "sequence": args.seq,
            "source": "kitti" if args.data else "twin",
            "frames": [frames.start, frames.stop],
            "checkpoint": str(pipeline.checkpoint_path) if pipeline.checkpoint_path else None,
            "note": note,
        }
    )
    if args.json:
        print(json.dumps(out))
    else:
        print(format_table(out["rows"]))
        if note:
            print(f"note: {note}")
    return 0
