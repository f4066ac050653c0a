"""``flowviz simulate --seq 09 --frames N --out DIR [--seed S] [--poses POSES.txt]
[--replay-tracking ROOT --tracking-seq NNNN] [--camera] [--camera-scale S] [--json]``: write a
synthetic KITTI twin.

The output is KITTI odometry layout (``DIR/sequences/NN/velodyne``, ``calib.txt``,
``times.txt``, ``DIR/poses/NN.txt``) plus tracking-style labels (``label_02.txt``) and
per-frame ground truth (``gt/NNNNNN.npz``); see ``docs/sim.md``. ``--camera`` adds the left
colour camera, ``image_2/NNNNNN.png`` with per-pixel ground truth ``gt/camera_NNNNNN.npz``
(``docs/camera.md``); it is off by default because a frame then takes 2-3 times as long
(an image and its ground truth cost about 0.2 s at the default scale, a scan 0.07-0.1 s). Progress goes to stderr; ``--json`` prints one summary object on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from flowcore.errors import FlowvizError

DEFAULT_SCALE = 0.5  # flowcore.sim.camera.DEFAULT_CAMERA_SCALE (not imported: --help stays cheap)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--seq", required=True, help="twin id 00-21 (00-10 take KITTI odometry's lengths)"
    )
    p.add_argument(
        "--frames", type=int, required=True, help="number of frames to write (from frame 0)"
    )
    p.add_argument("--out", type=Path, required=True, help="output root (KITTI odometry layout)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--poses",
        type=Path,
        default=None,
        help="KITTI poses file: the ego follows it, the town is laid along it",
    )
    p.add_argument(
        "--replay-tracking",
        type=Path,
        default=None,
        metavar="TRACKING_ROOT",
        help="replay a KITTI tracking sequence: the folder holding training/{oxts,calib,label_02}",
    )
    p.add_argument(
        "--tracking-seq",
        default=None,
        metavar="NNNN",
        help="tracking sequence to replay (with --replay-tracking)",
    )
    p.add_argument(
        "--camera",
        action="store_true",
        help="also render the left colour camera (image_2 + per-pixel ground truth, "
        "docs/camera.md); off by default: frames take 2-3 times as long",
    )
    p.add_argument(
        "--camera-scale",
        type=float,
        default=None,
        metavar="S",
        help=f"image scale against KITTI's 1241 x 376, 0 < S <= 1 (default {DEFAULT_SCALE}: "
        "621 x 188); calib.txt holds the scaled projections; implies --camera",
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")


def run(args: argparse.Namespace) -> int:
    from flowcore.sim.twin import write_sequence

    if (args.replay_tracking is None) != (args.tracking_seq is None):
        raise FlowvizError("--replay-tracking and --tracking-seq go together")
    if args.poses is not None and args.replay_tracking is not None:
        raise FlowvizError("--poses and --replay-tracking exclude each other")
    if args.poses is not None and not args.poses.is_file():
        raise FlowvizError(f"{args.poses}: poses file does not exist")
    if args.frames <= 0:
        raise FlowvizError(f"--frames must be positive, got {args.frames}")
    camera_scale = None
    if args.camera or args.camera_scale is not None:
        camera_scale = DEFAULT_SCALE if args.camera_scale is None else args.camera_scale
        if not 0.0 < camera_scale <= 1.0:  # NaN fails too
            raise FlowvizError(f"--camera-scale must be in (0, 1], got {args.camera_scale}")
    replay = None if args.replay_tracking is None else (args.replay_tracking, args.tracking_seq)
    from flowcore.fileio import ensure_writable_dir, output_errors

    ensure_writable_dir(args.out)
    t0 = time.perf_counter()
    with output_errors(args.out):
        root = write_sequence(
            args.seq,
            args.out,
            args.frames,
            args.seed,
            poses_path=args.poses,
            replay=replay,
            progress=True,
            camera_scale=camera_scale,
        )
    seconds = time.perf_counter() - t0
    summary = {
        "out": str(root),
        "seq": f"{int(args.seq):02d}",
        "seed": args.seed,
        "frames": args.frames,
        "seconds": round(seconds, 3),
        "scans_per_s": round(args.frames / seconds, 3) if seconds > 0 else None,
        "camera_scale": camera_scale,
        "image_size_wh": None,
    }
    if camera_scale is not None:
        from flowcore.sim.camera import image_size

        summary["image_size_wh"] = list(image_size(camera_scale))
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {args.frames} frames of twin {summary['seq']} to {root} in {seconds:.1f} s",
            file=sys.stderr,
        )
    return 0
