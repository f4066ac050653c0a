"""How the small-object registration of ``flowcore.refine`` was held to the real scans
(``docs/model.md``, "Small objects, ground cells and a second ego pass").

    python examples/small_object_thresholds.py [--frames 0:200] [--step 4] [--scans DIR]

Every small tall object (3-80 cells) that no mover of the refinement holds is registered
as :func:`flowcore.refine.refine_small_objects` does, on the pairs of twin 08 (the
validation twin; every ``step``-th pair of ``frames``) and on the real KITTI scans of
``../shared/data``. Per threshold set (cost margin against the ego motion's cost, least
shift in cells, least share of agreeing cells), it prints how many objects per pair it
would call moving: on the twin, split by the ground truth into true movers (their true
shift beyond the ego flow at least 0.5 cell) and still objects; on the real scans, all of
them (a drive of about 0.1 m per frame, where few objects move). The shipped thresholds
are :data:`flowcore.refine.SMALL_OBJECT_MARGIN`, ``SMALL_OBJECT_MIN_SHIFT_CELLS`` and
``SMALL_OBJECT_MIN_AGREE``. About 3 minutes on one core.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

from flowcore.eval.baselines import layer_image_u8
from flowcore.frame import Frame
from flowcore.grid.gt import ego_flow_cells
from flowcore.pipeline import FlowPipeline
from flowcore.refine import (
    REFINE_LABELS,
    SMALL_OBJECT_MARGIN,
    SMALL_OBJECT_MIN_AGREE,
    SMALL_OBJECT_MIN_SHIFT_CELLS,
    SMALL_OBJECT_RADIUS_CELLS,
    ego_cells,
    height_cost,
    refine_ego,
    refine_objects,
    small_tall_objects,
)
from flowcore.sources import open_sequence
from flowcore.teacher.register import register_cluster

ROOT = Path(
    os.environ.get("FLOWVIZ_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)
SCANS = ROOT / "kitti" / "raw_scans" / "velodyne_points" / "data"
# (margin, least shift cells, least agreement)
THRESHOLDS = [
    (0.8, 0.5, 0.0),
    (0.6, 0.5, 0.0),
    (0.5, 1.0, 0.6),
    (0.8, 2.0, 0.0),
    (0.5, 2.0, 0.0),
    (SMALL_OBJECT_MARGIN, SMALL_OBJECT_MIN_SHIFT_CELLS, SMALL_OBJECT_MIN_AGREE),
]


def object_features(pipe: FlowPipeline, f1: Frame, f2: Frame) -> list[dict]:
    """The small objects of one pair, registered: cost, ego cost, agreement, shift, and
    (on the twin) the true shift beyond the ego flow."""
    r = pipe.run(f1, f2)  # pipe.refine == "none": the network's flow and fit
    h1, h2 = r.grid_1.layer("max_height"), r.grid_2.layer("max_height")
    T = refine_ego(
        h1, h2, ego_cells(h1, r.occupancy_1, r.flow_fw, r.motion_flow), r.T_2_from_1, pipe.spec
    )
    ego = ego_flow_cells(T, pipe.spec).astype(np.float32)
    i1, i2 = layer_image_u8(r.grid_1), layer_image_u8(r.grid_2)
    ref = refine_objects(
        i1, i2, r.flow_fw, r.flow_bw, ego, occupancy_1=r.occupancy_1, small_objects=False
    )
    tol_u8 = REFINE_LABELS.warp_tol_m / 3.0 * 255.0
    out = []
    for rows, cols in small_tall_objects(i1, ref.moving):
        e = ego[:, rows, cols]
        start = np.round((r.flow_fw[:, rows, cols] - e).mean(axis=1))
        fit = register_cluster(
            i1, i2, rows, cols, e + start[:, None], radius=SMALL_OBJECT_RADIUS_CELLS, tol_u8=tol_u8
        )
        true = (
            None
            if r.gt_flow is None
            else float(np.hypot(*(r.gt_flow[:, rows, cols] - e).mean(axis=1)))
        )
        out.append(
            dict(
                ambiguous=fit.ambiguous,
                ratio=fit.cost / max(height_cost(i1, i2, rows, cols, e), 1e-9),
                agree=fit.agree,
                shift=float(np.hypot(*(start + fit.shift))),
                true_shift=true,
            )
        )
    return out


def accepted(o: dict, margin: float, shift: float, agree: float) -> bool:
    return (
        not o["ambiguous"] and o["ratio"] <= margin and o["shift"] >= shift and o["agree"] >= agree
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="0:200")
    ap.add_argument("--step", type=int, default=4)
    ap.add_argument("--scans", type=Path, default=SCANS)
    args = ap.parse_args()
    a, b = (int(x) for x in args.frames.split(":"))
    torch.set_num_threads(1)
    pipe = FlowPipeline.from_checkpoint(None, tile_cells=160, refine="none")
    seq = open_sequence("08")
    twin = [
        object_features(pipe, seq.frame(i), seq.frame(i + 1)) for i in range(a, b - 1, args.step)
    ]
    paths = sorted(args.scans.glob("*.bin"))
    frames = [
        Frame(i, np.fromfile(p, np.float32).reshape(-1, 4), None) for i, p in enumerate(paths)
    ]
    real = [object_features(pipe, frames[i], frames[i + 1]) for i in range(len(frames) - 1)]
    n_obj = sum(map(len, twin)) / len(twin)
    n_mov = sum(o["true_shift"] >= 0.5 for p in twin for o in p) / len(twin)
    print(f"twin 08: {len(twin)} pairs, {n_obj:.1f} small objects per pair, {n_mov:.1f} moving")
    if real:
        print(
            f"real scans: {len(real)} pairs, {sum(map(len, real)) / len(real):.1f} small objects per pair"
        )
    else:
        print(f"real scans: none in {args.scans}", file=sys.stderr)
    print(
        "| margin | least shift cells | least agreement | twin movers found per pair | twin still objects called moving per pair | real objects called moving per pair |"
    )
    print("|---|---|---|---|---|---|")
    for m, s, g in THRESHOLDS:
        tp = sum(accepted(o, m, s, g) and o["true_shift"] >= 0.5 for p in twin for o in p) / len(
            twin
        )
        fp = sum(accepted(o, m, s, g) and o["true_shift"] < 0.5 for p in twin for o in p) / len(
            twin
        )
        rl = (
            "-"
            if not real
            else f"{sum(accepted(o, m, s, g) for p in real for o in p) / len(real):.1f}"
        )
        print(f"| {m} | {s} | {g} | {tp:.1f} | {fp:.1f} | {rl} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
