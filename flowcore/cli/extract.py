"""``flowviz extract --seq 09 --frame I --modality grid|camera --depth K --out DIR [--json]``.

Recursive moving-object extraction (paper Sec. IV; flowcore.extract) on the pair
(I-1, I), as the app's frame I: the flow f_{2<-1} from frame I-1 to frame I, then up to K
rigid motions, level 0 the ego motion. Writes ``DIR/level_<k>.png`` (the level's mask:
255 in it, 0 elsewhere; frame I-1's grid, forward up), ``DIR/levels.png`` (all levels in
their colours) and ``DIR/extract.json`` (what ``--json`` prints).

``--flow model`` (default) takes the network's flow (the shipped checkpoint or
``--checkpoint``; without either, untrained weights with a warning, as ``flowviz eval``
does); ``--flow gt`` the twin's rasterised ground truth; ``--flow dis`` the DIS optical
flow baseline. On the twin every level is scored against the ground truth (``gt_iou``
and motion errors); elsewhere those are null.

``--modality camera`` (flowcore.camera.extract, docs/camera_pipeline.md) runs the same
recursion on the optical flow of the camera images (``image_2``) with five-point fits:
``--flow gt`` the twin's camera ground-truth flow, ``--flow dis`` OpenCV DIS on the two
images; ``--flow model`` the trained camera frontend (the shipped ``camera.pt`` or a
camera ``--checkpoint``; exit 2 where there is none). Masks are on frame I-1's image (``level_<k>.png``, ``levels.png``,
``overlay.png``: the image tinted with the level colours); ``--threshold`` is in pixels
(default 0.1 for gt, 1.0 for dis and model) and ``--min-cells`` counts pixels (default 50). Level 0's
motion is also given scaled by the reference translation norm of the sequence's poses
(ground truth on the twin), in the camera and the lidar frame.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flowcore.errors import FlowvizError
from flowcore.refine import DEFAULT_REFINE, REFINE_HELP, REFINE_MODES

FLOW_CHOICES = ("model", "gt", "dis")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--seq",
        required=True,
        help="sequence id: the twin NN without --data; with it NN (odometry), NNNN "
        "(tracking) or DATE_drive_NNNN_sync (raw)",
    )
    from flowcore.sources import DATA_ROOT_HELP

    p.add_argument("--data", type=Path, default=None, help=DATA_ROOT_HELP)
    p.add_argument(
        "--frame", type=int, required=True, help="frame I >= 1: the pair (I-1, I), as in the app"
    )
    p.add_argument("--modality", choices=("grid", "camera"), default="grid")
    p.add_argument("--depth", type=int, default=3, help="levels incl. the ego motion (default 3)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--flow", choices=FLOW_CHOICES, default="model", help="flow source (default model)"
    )
    p.add_argument(
        "--cells",
        choices=("occupied", "obstacles"),
        default="occupied",
        help="cells to explain: every occupied cell (default) or those >= 0.3 m above ground",
    )
    from flowcore.train.default import CHECKPOINT_HELP

    p.add_argument("--checkpoint", type=Path, default=None, help=CHECKPOINT_HELP)
    p.add_argument(
        "--refine",
        choices=REFINE_MODES,
        default=DEFAULT_REFINE,
        help=REFINE_HELP,
    )
    p.add_argument("--extent", type=float, default=60.0, help="grid side in metres (default 60)")
    p.add_argument("--cell", type=float, default=0.15, help="cell size in metres (default 0.15)")
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="inlier residual threshold in cells (default: ExtractConfig's, 0.5); for "
        "--modality camera the epipolar error in pixels (default 0.1 gt, 1.0 dis)",
    )
    p.add_argument(
        "--min-cells",
        type=int,
        default=None,
        help="smallest level (default 8 cells; camera: 50 pixels)",
    )
    p.add_argument(
        "--mode",
        choices=("adaptive", "fixed"),
        default=None,
        help="adaptive (grid default without --threshold): inlier threshold from the flow's "
        "own residual spread (MAD), spatial coherence (docs/extract.md); fixed: the "
        "constant threshold (camera default)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _adaptive(args) -> bool:
    if args.mode == "adaptive" and args.threshold is not None:
        raise FlowvizError("--threshold sets a fixed threshold: not with --mode adaptive")
    return args.mode == "adaptive" or (args.mode is None and args.threshold is None)


def _config(args):
    from dataclasses import replace

    from flowcore.extract import ExtractConfig
    from flowcore.extract.config import ADAPTIVE

    if _adaptive(args):
        if args.min_cells is None:
            return ADAPTIVE
        try:
            return replace(ADAPTIVE, min_cells=args.min_cells)
        except ValueError as exc:
            raise FlowvizError(f"--min-cells: {exc}") from None
    kw = {}
    if args.threshold is not None:
        kw["inlier_threshold"] = args.threshold
    if args.min_cells is not None:
        kw["min_cells"] = args.min_cells
    try:
        return ExtractConfig(**kw)
    except ValueError as exc:
        raise FlowvizError(f"--threshold/--min-cells: {exc}") from None


def _pipeline(args, spec):
    from flowcore.pipeline import FlowPipeline

    try:
        return FlowPipeline.from_checkpoint(args.checkpoint, spec=spec, refine=args.refine), None
    except FlowvizError as exc:
        if args.checkpoint is not None:
            raise
        note = f"untrained weights ({exc})"
        print(f"flowviz extract: warning: {note}", file=sys.stderr)
        return FlowPipeline.untrained(spec=spec, refine=args.refine), note


def run(args: argparse.Namespace) -> int:
    if args.depth < 1:
        raise FlowvizError(f"--depth {args.depth}: must be >= 1 (1 = the ego motion only)")
    if args.modality == "camera":
        return _run_camera(args)
    from flowcore.extract import extract_motions
    from flowcore.extract.evaluate import score_pair
    from flowcore.extract.flows import pair_flow
    from flowcore.extract.report import extraction_record
    from flowcore.grid.spec import GridSpec
    from flowcore.sources import open_sequence

    try:
        spec = GridSpec(extent_m=args.extent, cell_m=args.cell)
    except ValueError as exc:
        raise FlowvizError(f"--extent/--cell: {exc}") from None
    config = _config(args)
    seq = open_sequence(args.seq, args.data)
    if not 1 <= args.frame < len(seq):
        raise FlowvizError(
            f"--frame {args.frame}: need 1 <= I < {len(seq)} (frame I is the pair (I-1, I); "
            "frame 0 has no previous frame)"
        )
    if args.out.exists() and not args.out.is_dir():
        raise FlowvizError(f"{args.out}: --out must be a directory")
    frame_1, frame_2 = seq.frame(args.frame - 1), seq.frame(args.frame)
    pipeline, note = _pipeline(args, spec) if args.flow == "model" else (None, None)
    print(
        f"flowviz extract: {args.flow} flow of pair ({frame_1.index}, {frame_2.index})",
        file=sys.stderr,
    )
    frame_0 = seq.frame(args.frame - 2) if args.frame >= 2 else None
    flow = pair_flow(
        args.flow, frame_1, frame_2, spec, pipeline=pipeline, cells=args.cells, frame_0=frame_0
    )
    extraction = extract_motions(
        flow.flow_cells, flow.weights, spec, depth=args.depth, config=config
    )
    scores = score_pair(extraction, frame_1, frame_2, spec) if frame_1.gt is not None else None
    out = {
        "sequence": args.seq,
        "source": "kitti" if args.data else "twin",
        "frame": args.frame,
        "pair": [frame_1.index, frame_2.index],
        "modality": "grid",
        "flow": args.flow,
        "cells": args.cells,
        "depth": args.depth,
        "grid": {"extent_m": spec.extent_m, "cell_m": spec.cell_m, "shape": list(spec.shape)},
        "config": _plain(config),
        "threshold_cells": extraction.threshold_cells,
        "sigma_cells": extraction.sigma_cells,
        "checkpoint": None
        if pipeline is None or pipeline.checkpoint_path is None
        else str(pipeline.checkpoint_path),
        "note": note,
        **extraction_record(extraction, scores, spec),
    }
    _write(args.out, extraction, out)
    if args.json:
        print(json.dumps(out))
    else:
        print(format_levels(out))
    return 0


def _plain(config) -> dict:
    from flowcore.config_io import to_dict

    return to_dict(config)


def _write(out_dir: Path, extraction, out: dict) -> None:
    from flowcore.extract import levels_to_rgb
    from flowcore.extract.render import mask_to_png_gray
    from flowcore.viz import encode_png

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        for lvl, rec in zip(extraction, out["levels"], strict=True):
            path = out_dir / f"level_{lvl.index}.png"
            path.write_bytes(encode_png(mask_to_png_gray(lvl.mask)))
            rec["mask"] = str(path)
        out["levels_png"] = str(out_dir / "levels.png")
        (out_dir / "levels.png").write_bytes(encode_png(levels_to_rgb(extraction)))
        (out_dir / "extract.json").write_text(json.dumps(out, indent=1))
    except OSError as exc:
        raise FlowvizError(f"{out_dir}: cannot write the outputs ({exc.strerror})") from None


def _fmt(v, f="{:.3f}") -> str:
    return "-" if v is None else f.format(v)


def format_levels(out: dict) -> str:
    """A readable table of the levels (None as '-')."""
    lines = [
        f"pair {tuple(out['pair'])}, flow {out['flow']}: {len(out['levels'])} of "
        f"{out['depth']} level(s)",
        "level | cells | yaw deg | t m | res cells | gt | IoU | t err m | yaw err deg",
    ]
    for r in out["levels"]:
        m = r["motion"]
        lines.append(
            f"{r['level']} | {r['n_cells']} | {m['yaw_deg']:.3f} | "
            f"({m['t_m'][0]:.3f}, {m['t_m'][1]:.3f}) | {r['mean_residual_cells']:.3f} | "
            f"{_fmt(r['gt_instance'], '{}')} | {_fmt(r['gt_iou'])} | {_fmt(r['t_err_m'])} | "
            f"{_fmt(r['yaw_err_deg'])}"
        )
    if out["stop_reason"]:
        lines.append(f"note: {out['stop_reason']}")
    if out.get("note"):
        lines.append(f"note: {out['note']}")
    lines.append(f"masks: {out.get('levels_png')}")
    return "\n".join(lines)


# --- camera branch (flowcore.camera; docs/camera_pipeline.md) --------------------------


def _camera_config(args):
    from dataclasses import replace

    from flowcore.camera import CameraExtractConfig
    from flowcore.camera.extract import ADAPTIVE_CAMERA, DEFAULT_THRESHOLD_PX

    # adaptive (the default mode): MAD thresholds with the lidar's depth test, the
    # settings `flowviz bench extract` measures (docs/extract.md); --mode fixed or
    # --threshold: the fixed per-source pixel thresholds
    if args.mode == "adaptive" and _adaptive(args):
        try:
            return (
                ADAPTIVE_CAMERA
                if args.min_cells is None
                else replace(ADAPTIVE_CAMERA, min_pixels=args.min_cells)
            )
        except ValueError as exc:
            raise FlowvizError(f"--min-cells: {exc}") from None
    kw = {"inlier_threshold_px": DEFAULT_THRESHOLD_PX[args.flow]}
    if args.threshold is not None:
        kw["inlier_threshold_px"] = args.threshold
    if args.min_cells is not None:
        kw["min_pixels"] = args.min_cells
    try:
        return CameraExtractConfig(**kw)
    except ValueError as exc:
        raise FlowvizError(f"--threshold/--min-cells: {exc}") from None


def _camera_network(args: argparse.Namespace):
    """The camera networks of ``--checkpoint`` or the shipped ones (``--flow model``)."""
    from flowcore.camera.network import default_camera_checkpoint_path, load_camera_checkpoint

    path = args.checkpoint if args.checkpoint is not None else default_camera_checkpoint_path()
    return load_camera_checkpoint(path)[0]


def _run_camera(args: argparse.Namespace) -> int:
    from flowcore.camera.pair import camera_pair

    if args.flow != "model" and args.checkpoint is not None:
        raise FlowvizError(f"--checkpoint is for --flow model, not --flow {args.flow}")
    network = _camera_network(args) if args.flow == "model" else None
    config = _camera_config(args)
    seq = _open(args)
    print(
        f"flowviz extract: camera {args.flow} flow of pair ({args.frame - 1}, {args.frame})",
        file=sys.stderr,
    )
    pair = camera_pair(seq, args.frame, args.flow, depth=args.depth, config=config, network=network)
    out = {
        "sequence": args.seq,
        "source": "kitti" if args.data else "twin",
        "frame": args.frame,
        "pair": [args.frame - 1, args.frame],
        "modality": "camera",
        "flow": args.flow,
        "depth": args.depth,
        "image": pair.image_record(),
        "config": _plain(config),
        "threshold_px": pair.extraction.threshold_px,
        "sigma_px": pair.extraction.sigma_px,
        "checkpoint": None if network is None else str(network.path),
        "note": None,
        **pair.record(),
    }
    _write_camera(args.out, pair, out)
    if args.json:
        print(json.dumps(out))
    else:
        print(format_camera_levels(out))
    return 0


def _open(args):
    from flowcore.sources import open_sequence

    seq = open_sequence(args.seq, args.data)
    if not 1 <= args.frame < len(seq):
        raise FlowvizError(
            f"--frame {args.frame}: need 1 <= I < {len(seq)} (frame I is the pair (I-1, I); "
            "frame 0 has no previous frame)"
        )
    if args.out.exists() and not args.out.is_dir():
        raise FlowvizError(f"{args.out}: --out must be a directory")
    return seq


def _write_camera(out_dir: Path, pair, out: dict) -> None:
    from flowcore.extract import levels_to_rgb
    from flowcore.extract.render import mask_to_png_gray
    from flowcore.viz import encode_png

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        for lvl, rec in zip(pair.extraction, out["levels"], strict=True):
            path = out_dir / f"level_{lvl.index}.png"
            path.write_bytes(encode_png(mask_to_png_gray(lvl.mask)))
            rec["mask"] = str(path)
        out["levels_png"] = str(out_dir / "levels.png")
        (out_dir / "levels.png").write_bytes(encode_png(levels_to_rgb(pair.extraction)))
        if pair.image_1 is not None:
            out["overlay_png"] = str(out_dir / "overlay.png")
            (out_dir / "overlay.png").write_bytes(encode_png(pair.overlay()))
        (out_dir / "extract.json").write_text(json.dumps(out, indent=1))
    except OSError as exc:
        raise FlowvizError(f"{out_dir}: cannot write the outputs ({exc.strerror})") from None


def format_camera_levels(out: dict) -> str:
    """A readable table of the camera levels (None as '-')."""
    lines = [
        f"pair {tuple(out['pair'])}, camera, flow {out['flow']}: {len(out['levels'])} of "
        f"{out['depth']} level(s)",
        "level | pixels | rot deg | t_unit | res px | gt | IoU | rot err deg | t dir err deg",
    ]
    for r in out["levels"]:
        m = r["motion"]
        t = m["t_unit"]
        lines.append(
            f"{r['level']} | {r['n_cells']} | {_fmt(m['rotation_deg'])} | "
            f"({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}) | {_fmt(r['mean_residual_px'])} | "
            f"{_fmt(r['gt_instance'], '{}')} | {_fmt(r['gt_iou'])} | {_fmt(r['rot_err_deg'])} | "
            f"{_fmt(r['t_dir_err_deg'])}"
        )
    if out["stop_reason"]:
        lines.append(f"note: {out['stop_reason']}")
    lines.append(f"masks: {out.get('levels_png')}")
    return "\n".join(lines)
