"""How the three-scan walker test of ``flowcore.refine`` was chosen on twin 08 and held to
the real scans (``docs/model.md``, "Walkers from three scans").

    python examples/walker_thresholds.py [--frames 1:200] [--step 4] [--scans DIR]

For every ``step``-th frame t of ``frames`` on twin 08 (the validation twin), the pair
(t, t+1) is refined on two scans as the shipped pipeline does, and every small tall object
it leaves on the ego flow (:func:`flowcore.refine.small_tall_objects`) gets the three-scan
velocity fit (:func:`flowcore.refine.fit_walker`, with the scan t-1). The same runs on the
triples of the real KITTI scans in ``../shared/data``. Per threshold set (joint cost
margin against standing still, least speed in cells per frame, most disagreement of each
scan alone with the joint velocity), it prints how many objects per pair it would call
moving: on the twin split by the ground truth into walkers (true shift beyond the ego flow
0.5-2.5 cells), other movers and still objects (below 0.5 cell); on the real scans all of
them. The shipped set is :data:`flowcore.refine.WALKER_MARGIN`,
``WALKER_MIN_SPEED_CELLS`` and ``WALKER_MAX_DISAGREE_CELLS``. About 2 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from flowcore.eval.baselines import layer_image_u8
from flowcore.frame import Frame
from flowcore.paths import shared_data_dir
from flowcore.pipeline import FlowPipeline
from flowcore.refine import (
    WALKER_MARGIN,
    WALKER_MAX_DISAGREE_CELLS,
    WALKER_MIN_SPEED_CELLS,
    RefinedFlow,
    ego_flow_before,
    fit_walker,
    small_tall_objects,
    smoothed_for_walkers,
)
from flowcore.sources import open_sequence

SCANS = (
    (shared_data_dir() or Path("../shared/data"))
    / "kitti"
    / "raw_scans"
    / "velodyne_points"
    / "data"
)
# (margin, least speed cells per frame, most disagreement cells)
THRESHOLDS = [
    (0.5, 0.75, 99.0),
    (0.5, 0.5, 0.5),
    (0.6, 0.75, 0.5),
    (0.7, 0.75, 0.5),
    (0.5, 0.75, 0.25),
    (WALKER_MARGIN, WALKER_MIN_SPEED_CELLS, WALKER_MAX_DISAGREE_CELLS),
]


def object_fits(pipe: FlowPipeline, f0: Frame, f1: Frame, f2: Frame) -> list[dict]:
    """The walker fits of the small objects the two-scan refinement of (f1, f2) leaves on
    the ego flow, with (on the twin) each object's true shift beyond the ego flow."""
    r = pipe.run(f1, f2)  # two scans: no grid_0
    g0 = pipe.grids(f0)
    refined = RefinedFlow(r.refined_flow, r.refined_moving_mask, 0)
    ego_bw = ego_flow_before(
        r.grid_1.layer("max_height"), g0.layer("max_height"), r.occupancy_1, refined,
        r.motion_flow, r.T_2_from_1, pipe.spec,
    )  # fmt: skip
    i0, i1, i2 = layer_image_u8(g0), layer_image_u8(r.grid_1), layer_image_u8(r.grid_2)
    s0, s1, s2 = smoothed_for_walkers(i0, i1, i2)
    out = []
    for rows, cols in small_tall_objects(i1, r.refined_moving_mask):
        e_fw = r.motion_flow[:, rows, cols].astype(np.float64)
        fit = fit_walker(s0, s1, s2, rows, cols, e_fw, ego_bw[:, rows, cols])
        true = None if r.gt_flow is None else (r.gt_flow[:, rows, cols] - e_fw).mean(axis=1)
        out.append(
            dict(
                ratio=fit.ratio,
                speed=float(np.hypot(*fit.velocity)),
                disagree=float(
                    max(
                        np.hypot(*(fit.forward - fit.velocity)),
                        np.hypot(*(fit.backward - fit.velocity)),
                    )
                ),
                true_shift=None if true is None else float(np.hypot(*true)),
                error=None if true is None else float(np.hypot(*(fit.velocity - true))),
            )
        )
    return out


def accepted(o: dict, margin: float, speed: float, disagree: float) -> bool:
    return o["ratio"] <= margin and o["speed"] >= speed and o["disagree"] <= disagree


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="1:200")
    ap.add_argument("--step", type=int, default=4)
    ap.add_argument("--scans", type=Path, default=SCANS)
    args = ap.parse_args()
    a, b = (int(x) for x in args.frames.split(":"))
    if a < 1:
        ap.error("--frames must start at 1 or later (frame t needs the scan t-1)")
    pipe = FlowPipeline.from_checkpoint(None)
    seq = open_sequence("08")
    twin = [
        object_fits(pipe, seq.frame(t - 1), seq.frame(t), seq.frame(t + 1))
        for t in range(a, b - 1, args.step)
    ]
    paths = sorted(args.scans.glob("*.bin"))
    frames = [
        Frame(i, np.fromfile(p, np.float32).reshape(-1, 4), None) for i, p in enumerate(paths)
    ]
    real = [object_fits(pipe, *frames[t - 1 : t + 2]) for t in range(1, len(frames) - 1)]
    objs = [o for p in twin for o in p]
    walker = [0.5 <= o["true_shift"] < 2.5 for o in objs]
    print(
        f"twin 08: {len(twin)} pairs, {len(objs) / len(twin):.1f} small objects per pair left "
        f"on the ego flow, {sum(walker) / len(twin):.2f} of them walkers"
    )
    if real:
        n_real = sum(map(len, real)) / len(real)
        print(f"real scans: {len(real)} triples, {n_real:.1f} small objects per pair")
    else:
        print(f"real scans: none in {args.scans}", file=sys.stderr)
    print(
        "| margin | least speed cells | most disagreement cells | twin walkers found per pair "
        "| their median velocity error cells | twin other movers | twin still objects called "
        "moving | real objects called moving per pair |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for m, s, d in THRESHOLDS:
        hit = [accepted(o, m, s, d) for o in objs]
        found = [o for o, h, w in zip(objs, hit, walker, strict=True) if h and w]
        other = sum(
            h and not w and o["true_shift"] >= 2.5
            for o, h, w in zip(objs, hit, walker, strict=True)
        )
        still = sum(h and o["true_shift"] < 0.5 for o, h in zip(objs, hit, strict=True))
        err = f"{np.median([o['error'] for o in found]):.2f}" if found else "-"
        rl = (
            "-"
            if not real
            else f"{sum(accepted(o, m, s, d) for p in real for o in p) / len(real):.2f}"
        )
        print(
            f"| {m} | {s} | {d} | {len(found) / len(twin):.2f} | {err} | {other / len(twin):.2f} "
            f"| {still / len(twin):.2f} | {rl} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
