"""The networks' ego motion on the real KITTI scans of ``../shared/data`` against KISS-ICP
(issue 16: "state what the teacher and student do on those scans").

    python examples/real_scans_motion.py [CHECKPOINT ...] [--scans DIR] [--tile-cells N]
    python examples/real_scans_motion.py --teacher [--scans DIR]

The five real Velodyne scans have no poses, so the reference is KISS-ICP on each pair alone
(:func:`flowcore.teacher.odometry.pair_motion`), which the teacher's motion check found
within 0.012-0.034 m of the robust fit of the grids' DIS flow (docs/teacher.md). Per
checkpoint ("default" = the shipped network) and pair: the network's fitted motion
(the pipeline's rigid fit of its flow, as the app and eval compute it) against KISS-ICP's,
as the translation difference in metres and the yaw difference in degrees; and the movers
the pipeline's object refinement registers on the pair (``flowcore.refine``: their count as
connected sets of cells, and their share of the occupied cells).

``--teacher``: what the teacher labels on each pair instead, with DIS's movers (the default
labels) and with the movers registered on their own (``mover_flow: search``, the t8
labels): its movers, the share of occupied cells it calls moving, and the share it labels
with confidence. The scans hold no ground truth; a drive this slow shows whether the
labels invent motion.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

from flowcore.frame import Frame
from flowcore.pipeline import FlowPipeline
from flowcore.teacher.odometry import pair_motion

ROOT = Path(
    os.environ.get("FLOWVIZ_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)
SCANS = ROOT / "kitti" / "raw_scans" / "velodyne_points" / "data"


def yaw_deg(T: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="*", default=["default"])
    ap.add_argument("--scans", type=Path, default=SCANS)
    ap.add_argument("--tile-cells", type=int, default=None, help="default: the checkpoint's")
    ap.add_argument("--teacher", action="store_true", help="the teacher's labels instead")
    args = ap.parse_args()
    paths = sorted(args.scans.glob("*.bin"))
    if len(paths) < 2:
        print(f"real_scans_motion: fewer than two scans in {args.scans}", file=sys.stderr)
        return 2
    scans = [np.fromfile(p, np.float32).reshape(-1, 4) for p in paths]
    frames = [Frame(i, s, None) for i, s in enumerate(scans)]
    kiss = [pair_motion(scans[i][:, :3], scans[i + 1][:, :3]) for i in range(len(scans) - 1)]
    if args.teacher:
        return teacher_table(frames, kiss)
    print(
        "| network | pair | KISS-ICP t (m), yaw (deg) | network t (m), yaw (deg) | |dt| m "
        "| |dyaw| deg | refined movers | moving % of occupied |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for ck in args.checkpoints:
        tile = {} if args.tile_cells is None else {"tile_cells": args.tile_cells or None}
        pipe = FlowPipeline.from_checkpoint(None if ck == "default" else ck, **tile)
        dts, dys = [], []
        for i, T_kiss in enumerate(kiss):
            before = frames[i - 1] if i > 0 else None  # the refinement's walkers read it
            r = pipe.run(frames[i], frames[i + 1], grid_0=pipe.previous_grid(before))
            T_net = r.T_2_from_1
            movers, moving_pct = "-", "-"
            if r.refined_moving_mask is not None:
                movers = str(ndimage.label(r.refined_moving_mask, np.ones((3, 3), bool))[1])
                share = r.refined_moving_mask[r.occupancy_1].mean()
                moving_pct = f"{100.0 * share:.2f}"
            dt = float(np.linalg.norm(T_net[:2, 3] - T_kiss[:2, 3]))
            dy = abs(yaw_deg(T_net) - yaw_deg(T_kiss))
            dts.append(dt)
            dys.append(dy)
            print(
                f"| {Path(ck).name} | {i}-{i + 1} | {np.linalg.norm(T_kiss[:2, 3]):.3f}, "
                f"{yaw_deg(T_kiss):.3f} | {np.linalg.norm(T_net[:2, 3]):.3f}, {yaw_deg(T_net):.3f} "
                f"| {dt:.3f} | {dy:.3f} | {movers} | {moving_pct} |"
            )
        print(f"| {Path(ck).name} | mean | | | {np.mean(dts):.3f} | {np.mean(dys):.3f} | | |")
    return 0


def teacher_table(frames: list[Frame], kiss: list[np.ndarray]) -> int:
    """The teacher's labels per pair, for the default labels and the search labels."""
    from flowcore.eval.baselines import layer_image_u8
    from flowcore.teacher import SEARCH_LABELS, TeacherConfig, pair_teacher

    configs = {"dis movers (default)": TeacherConfig(), "search (t8)": SEARCH_LABELS}
    pipe = FlowPipeline.from_checkpoint(None)
    print("| labels | pair | movers | moving cells % of occupied | confident % of occupied |")
    print("|---|---|---|---|---|")
    images = [layer_image_u8(pipe.grids(f)) for f in frames]  # once, for every setting
    for name, cfg in configs.items():
        for i, T_kiss in enumerate(kiss):
            im1 = images[i]
            fw, _ = pair_teacher(im1, images[i + 1], T_kiss, pipe.spec, cfg)
            occ = im1 > 0
            print(
                f"| {name} | {i}-{i + 1} | {fw.n_movers} | {100 * fw.moving[occ].mean():.2f} "
                f"| {100 * (fw.confidence[occ] > 0).mean():.1f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
