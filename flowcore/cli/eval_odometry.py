"""``flowviz eval-odometry --gt GT.txt --est EST.txt [--align ...] [--json]``.

KITTI odometry metrics of two trajectory files (12 floats a line, or 13 with the frame
index first); the maths is :func:`flowcore.eval.odometry_metrics.compute_odometry_metrics`.
With ``--json`` exactly one JSON object goes to stdout, else a table. Unreadable files and
trajectories with no defined answer exit 2 with a one-line message (via the dispatcher).
"""

from __future__ import annotations

import argparse
import sys

from flowcore.errors import DegenerateInputError
from flowcore.eval.alignment import ALIGNERS
from flowcore.eval.odometry_metrics import compute_odometry_metrics
from flowcore.kitti.formats import read_poses_indexed


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gt", required=True, help="ground-truth poses (KITTI poses/NN.txt)")
    p.add_argument("--est", required=True, help="estimated poses, same format")
    p.add_argument(
        "--align",
        choices=list(ALIGNERS),
        default="none",
        help="align the estimate first: none (devkit), scale, 6dof or 7dof (Umeyama)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _fmt(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def format_table(metrics: dict) -> str:
    """The readable form of :func:`compute_odometry_metrics`' dict."""
    m = metrics
    lines = [
        f"frames {m['n_frames']}  align {m['align']} (scale {m['align_scale']:.6g})",
        f"translation drift  {_fmt(m['t_err_pct'], '.4f')} %",
        f"rotation drift     {_fmt(m['r_err_deg_per_100m'], '.4f')} deg/100m"
        f"  ({_fmt(m['r_err_deg_per_m'], '.6f')} deg/m, {m['n_segments']} segments)",
        f"ATE (RMSE)         {m['ate_m']:.4f} m",
        f"RPE (consecutive)  {_fmt(m['rpe_m'], '.4f')} m  {_fmt(m['rpe_deg'], '.4f')} deg"
        f"  ({m['n_rpe_pairs']} pairs)",
        "",
        f"{'length m':>8}  {'segments':>8}  {'t_err %':>9}  {'r_err deg/m':>11}",
    ]
    for row in m["per_length"]:
        lines.append(
            f"{row['length_m']:>8}  {row['n_segments']:>8}  {_fmt(row['t_err_pct'], '9.4f'):>9}"
            f"  {_fmt(row['r_err_deg_per_m'], '11.6f'):>11}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    frame_idx_gt, poses_gt = read_poses_indexed(args.gt)
    frame_idx_est, poses_est = read_poses_indexed(args.est)
    try:
        metrics = compute_odometry_metrics(
            frame_idx_gt, poses_gt, frame_idx_est, poses_est, align=args.align
        )
    except DegenerateInputError as exc:
        raise DegenerateInputError(f"{args.gt} vs {args.est}: {exc}") from exc
    if args.json:
        from flowcore.jsonsafe import dumps_finite

        print(dumps_finite(metrics))  # inf/NaN -> null, named in "notes"
    else:
        print(format_table(metrics))
    sys.stdout.flush()
    return 0
