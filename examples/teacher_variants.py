"""The teacher's labels as a flow, per label setting, on twin 08 (validation): box IoU, the
flow error on moving and static cells, and the confident labels' quality (docs/teacher.md,
"Movers registered on their own").

    python examples/teacher_variants.py [--seq 08] [--frames 0:200] [--step 10]

Per pair (i, i+1) of every ``step``-th frame: KISS-ICP's ego motion over the frames, the
labels of each setting, and DIS's flow beside them. Scored against the twin's truth:
``iou`` (boxes moved by the flow, yaw from DIS's fit for every row so that only the flow
differs), ``emov`` / ``esta`` (mean EPE in metres on occupied cells that move by more than
a cell / the others), ``wrong`` (confident labels, > 0.5, more than a cell off the truth)
and ``cover`` (truly moving occupied cells with a confident label within a cell).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np

from flowcore.eval.baselines import dis_flow, layer_image_u8
from flowcore.eval.propagation import boxes_on_grid, propagate_boxes, tracking_iou
from flowcore.grid.gt import rasterise_gt
from flowcore.pipeline import FlowPipeline
from flowcore.sources import open_sequence
from flowcore.teacher import SEARCH_LABELS, TeacherConfig, pair_teacher
from flowcore.teacher.odometry import kiss_icp_poses

VARIANTS = {
    "default (dis movers)": TeacherConfig(),
    "search, grown 3 (t8)": SEARCH_LABELS,
    "search, grown 3, clusters of 4": replace(SEARCH_LABELS, min_cluster_cells=4),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seq", default="08")
    ap.add_argument("--frames", default="0:200")
    ap.add_argument("--step", type=int, default=10)
    args = ap.parse_args()
    a, b = (int(x) for x in args.frames.split(":"))
    seq = open_sequence(args.seq, None)
    if seq.frame(a).gt is None:
        print("teacher_variants: needs the twin's ground truth", file=sys.stderr)
        return 2
    poses = kiss_icp_poses(seq, range(a, b + 1))
    pipe = FlowPipeline.from_checkpoint(None)
    spec = pipe.spec
    names = [*VARIANTS, "dis"]
    acc = {k: {"iou": [], "emov": [], "esta": [], "wrong": [], "cover": []} for k in names}
    for i in range(a, b, args.step):
        f1, f2 = seq.frame(i), seq.frame(i + 1)
        r = pipe.run(f1, f2, flow_fn=dis_flow)
        im1, im2 = layer_image_u8(r.grid_1), layer_image_u8(r.grid_2)
        T = np.linalg.inv(poses[i + 1 - a]) @ poses[i - a]
        gt = rasterise_gt(f1, f2, spec)
        occ = r.occupancy_1 > 0
        valid = (gt.valid > 0) & occ
        moving = valid & (np.hypot(*(gt.flow - gt.ego_flow)) > 1.0)
        boxes = f1.boxes.select(boxes_on_grid(f1.boxes, spec))
        yaw = float(np.arctan2(r.T_2_from_1[1, 0], r.T_2_from_1[0, 0]))
        flows = {"dis": (r.flow_fw, None)}
        for name, cfg in VARIANTS.items():
            fw, _ = pair_teacher(im1, im2, T, spec, cfg)
            flows[name] = (fw.flow, fw.confidence)
        for name, (flow, conf) in flows.items():
            moved = propagate_boxes(
                boxes, flow, occ, spec, yaw_delta_rad=yaw,
                max_height_1_m=r.grid_1.layer("max_height"),
            )  # fmt: skip
            _, ious = tracking_iou(moved, f2.boxes)
            s = acc[name]
            s["iou"] += ious[~np.isnan(ious)].tolist()
            err = np.hypot(*(flow - gt.flow))
            s["emov"].append(err[moving].mean() * spec.cell_m)
            s["esta"].append(err[valid & ~moving].mean() * spec.cell_m)
            if conf is not None:
                c = valid & (conf > 0.5)
                s["wrong"].append((err[c] > 1.0).mean())
                s["cover"].append(((err <= 1.0) & c)[moving].mean())
    print("| labels | box IoU % | EPE moving m | EPE static m | wrong | cover |")
    print("|---|---|---|---|---|---|")
    for name in names:
        s = acc[name]
        q = (
            f"{100 * np.mean(s['wrong']):.2f} % | {100 * np.mean(s['cover']):.1f} %"
            if s["wrong"]
            else "- | -"
        )
        print(
            f"| {name} | {100 * np.mean(s['iou']):.1f} | {np.mean(s['emov']):.3f} "
            f"| {np.mean(s['esta']):.3f} | {q} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
