"""``flowviz eval --seq 09 [--data ROOT] [--checkpoint CKPT] [--frames A:B] [--baselines]
[--modality grid|camera] [--json]``.

``--modality grid`` (the default): the grid rows of :mod:`flowcore.eval.runner` (model and,
with ``--baselines``, zero / DIS / Farneback / GT flow / KISS-ICP). ``--modality camera``:
the camera odometry rows of :mod:`flowcore.eval.camera_runner` (``camera_model`` and
``camera_model_fc`` of the shipped camera networks or a camera ``--checkpoint``,
``camera_dis`` and, with ``--baselines``, ``camera_gt_flow``),
scored in the same frame and with the same metrics; EPE in pixels there (``units``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flowcore.errors import FlowvizError
from flowcore.refine import DEFAULT_REFINE, REFINE_HELP, REFINE_MODES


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
    p.add_argument(
        "--seq",
        required=True,
        help="sequence id: the twin NN without --data; with it NN (odometry), NNNN "
        "(tracking) or DATE_drive_NNNN_sync (raw)",
    )
    from flowcore.sources import DATA_ROOT_HELP

    p.add_argument("--data", type=Path, default=None, help=DATA_ROOT_HELP)
    from flowcore.train.default import CHECKPOINT_HELP

    p.add_argument("--checkpoint", type=Path, default=None, help=CHECKPOINT_HELP)
    p.add_argument(
        "--refine",
        choices=REFINE_MODES,
        default=DEFAULT_REFINE,
        help=REFINE_HELP,
    )
    p.add_argument("--frames", default="0:200", help="A:B, B exclusive (default 0:200)")
    p.add_argument(
        "--baselines",
        action="store_true",
        help="grid: add zero, DIS, Farneback, GT flow, KISS-ICP rows; camera: add camera_gt_flow",
    )
    p.add_argument(
        "--modality",
        choices=("grid", "camera"),
        default="grid",
        help="grid (default): lidar grid-map rows; camera: five-point camera odometry rows",
    )
    p.add_argument(
        "--tile-cells",
        type=int,
        default=None,
        help="run the network on overlapping tiles of N cells (0: the whole grid in one pass); "
        "default: the checkpoint's training window + 16, rounded up to the network's stride",
    )
    p.add_argument(
        "--runtime",
        choices=("auto", "pytorch", "openvino", "onnxruntime"),
        default="auto",
        help="where the network runs (default auto: the measured default, PyTorch eager; a "
        "runtime that is absent or fails its check against PyTorch falls back to it)",
    )
    p.add_argument(
        "--precision",
        choices=("fp32", "bf16"),
        default="fp32",
        help="the network's precision (default fp32, the reference the eval rows are held to)",
    )
    p.add_argument(
        "--reference-runtime",
        choices=("pytorch", "openvino", "onnxruntime"),
        default=None,
        help="also run the same network on this runtime in fp32 on the same pairs (row "
        "model_reference) and report the rows' relative differences and the flow difference "
        "(reference_agreement)",
    )
    p.add_argument(
        "--reference-tile-cells",
        type=int,
        default=None,
        help="with --reference-runtime: the reference's tiles (0: one pass; default: the same "
        "as the model's), e.g. to set one pass and tiles side by side in one run",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    from flowcore.sources import open_sequence

    if args.modality == "camera" and args.tile_cells is not None:
        raise FlowvizError("--tile-cells is for grid maps; --modality camera runs whole images")
    seq = open_sequence(args.seq, args.data)
    frames = parse_frames(args.frames, len(seq))
    if args.modality == "camera":
        return _run_camera(args, seq, frames)
    return _run_grid(args, seq, frames)


def _report(args: argparse.Namespace, out: dict, frames: range, *, epe_unit: str) -> int:
    from flowcore.bench.env import bench_environment
    from flowcore.eval.rows import compare_to_baselines, format_comparison, format_table

    model = "camera_model" if args.modality == "camera" else "model"
    env = bench_environment(
        bf16=out.get("bf16", False),
        runtime=out.get("runtime", "pytorch-eager"),
        precision=out.get("precision"),
    )
    out = {**env, **out}
    out.update(
        {
            "sequence": args.seq,
            "source": "kitti" if args.data else "twin",
            "frames": [frames.start, frames.stop],
            "comparison": compare_to_baselines(out["rows"], model=model),
        }
    )
    if args.json:
        from flowcore.jsonsafe import dumps_finite

        print(dumps_finite(out))  # inf/NaN -> null, each named in "notes"
        return 0
    print(format_table(out["rows"], epe_unit=epe_unit))
    agree = out.get("reference_agreement")
    if agree:
        rel = ", ".join(
            f"{k} {'-' if v is None else f'{100 * v:.2f} %'}"
            for k, v in agree["relative_difference"].items()
        )
        print(
            f"\n{out.get('runtime')} {out.get('precision')} against "
            f"{agree['reference_runtime']['runtime']} fp32: {rel} (tolerance "
            f"{100 * agree['tolerance']:.0f} %, within: {agree['within_tolerance']}); flow "
            f"difference max {agree['flow_max_abs_diff_cells']:.2g} cells, mean "
            f"{agree['flow_mean_abs_diff_cells']:.2g}"
        )
    if out["comparison"]:
        print()
        print(format_comparison(out["comparison"], model=model))
    for note in [out.get("note"), *out.get("notes", [])]:
        if note:
            print(f"note: {note}")
    return 0


def _run_camera(args: argparse.Namespace, seq, frames: range) -> int:
    from flowcore.eval.camera_runner import evaluate_camera

    network = None
    if args.checkpoint is not None:
        from flowcore.camera.network import load_camera_checkpoint

        network = load_camera_checkpoint(args.checkpoint)[0]
    out = evaluate_camera(
        seq, frames=frames, baselines=args.baselines, progress=True, network=network
    )
    out["note"] = None
    return _report(args, out, frames, epe_unit="px")


def _run_grid(args: argparse.Namespace, seq, frames: range) -> int:
    from flowcore.eval.runner import evaluate
    from flowcore.pipeline import FlowPipeline

    note = None
    kwargs = {
        "runtime": args.runtime,
        "bf16_autocast": args.precision == "bf16",
        "refine": args.refine,
    }
    if args.tile_cells is not None:
        if args.tile_cells < 0 or 0 < args.tile_cells < 32:
            raise FlowvizError(f"--tile-cells {args.tile_cells}: need 0 (whole grid) or >= 32")
        kwargs["tile_cells"] = args.tile_cells or None
    try:
        pipeline = FlowPipeline.from_checkpoint(args.checkpoint, **kwargs)
    except FlowvizError as exc:
        if args.checkpoint is not None:
            raise
        pipeline = FlowPipeline.untrained(
            runtime=args.runtime, bf16_autocast=args.precision == "bf16", refine=args.refine
        )
        note = f"untrained weights ({exc})"
        print(f"flowviz eval: warning: {note}", file=sys.stderr)
    reference = None
    if args.reference_runtime is not None:
        from dataclasses import replace

        ref_tiles = pipeline.tile_cells
        if args.reference_tile_cells is not None:
            if args.reference_tile_cells < 0 or 0 < args.reference_tile_cells < 32:
                raise FlowvizError(
                    f"--reference-tile-cells {args.reference_tile_cells}: need 0 or >= 32"
                )
            ref_tiles = args.reference_tile_cells or None
        reference = replace(
            pipeline,
            runtime=args.reference_runtime,
            bf16_autocast=False,
            tile_cells=ref_tiles,
            runners=type(pipeline.runners)(),
        )
    out = evaluate(
        seq, pipeline, frames=frames, baselines=args.baselines, progress=True, reference=reference
    )
    info = pipeline.runtime_info()  # after the run: a fallback shows here
    out.update(
        {
            "runtime": info["runtime"],
            "precision": info["precision"],
            "bf16": info["precision"] == "bf16",
            "runtime_info": info,
            "checkpoint": str(pipeline.checkpoint_path) if pipeline.checkpoint_path else None,
            "tile_cells": pipeline.tile_cells,
            "refine": pipeline.refine,
            "note": note,
        }
    )
    return _report(args, out, frames, epe_unit="m")
