"""The adaptive extraction on a folder of real Velodyne scans, without ground truth
(issue 20: "run it on the real scans"; docs/extract.md, "Real scans").

``python -m flowcore.extract.real_scans SCAN_DIR --out DIR [--depth 6] [--json]``: every
consecutive pair of ``SCAN_DIR/*.bin`` (KITTI's float32 x, y, z, reflectance) gets the
grid maps, DIS flow both ways on the ``max_height`` layer, weights = occupancy x obstacle
cell x forward-backward consistency (what ``flowviz bench extract --flow dis`` uses),
and :func:`flowcore.extract.extract_motions` with
:data:`flowcore.extract.config.ADAPTIVE`; it writes ``DIR/real_scan_pair<k>_dis.png``
(the central ``--view`` metres, forward up, grey = level 0, colours = levels 1, 2, ...,
dark grey = weighted cells no level explains) and prints per pair the threshold and, per
level k >= 1, its cells, centroid and motion relative to the ego, plus its shape (the
ratio of the cells' principal spreads: a line of cells is a wall or kerb whose height
image flow is unconstrained along it, the aperture problem).

The camera part needs images, which the shared real data lacks (its README). What the
scans alone can check of it is the depth test's noise on real lidar data:
``--camera-calib CALIB`` (a KITTI tracking ``calib/NNNN.txt``; the scans came without
their own, and KITTI's are near-identical) projects both scans into the left colour
camera at the twin's image scale (0.5: 621 x 188) and takes the flow every static pixel
would have under the pair's ego motion (KISS-ICP on the two scans,
:func:`flowcore.teacher.odometry.pair_motion`); the relative depth residual of that
flow (:func:`flowcore.extract.camera_depth.depth_change_residual`) is then the scan's
own noise, sampling and motion distortion (no flow error), and its robust sigma gives the
threshold the adaptive camera extraction would use on such a pair.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def pair_extraction(points_1: np.ndarray, points_2: np.ndarray, spec, *, depth: int = 6):
    """(Extraction, its levels' summary list) of two (N, 4) scans (module docstring)."""
    import torch

    from flowcore.eval.baselines import dis_flow
    from flowcore.extract import extract_motions
    from flowcore.extract.adaptive import consistency_weights
    from flowcore.extract.config import ADAPTIVE
    from flowcore.extract.flows import obstacle_cells, occupancy
    from flowcore.frame import Frame
    from flowcore.grid import compute_grid, normalise_layers
    from flowcore.pipeline import PairInputs

    f1 = Frame(index=0, points_lidar=points_1, T_world_from_lidar=None)
    f2 = Frame(index=1, points_lidar=points_2, T_world_from_lidar=None)
    g1, g2 = compute_grid(points_1, spec), compute_grid(points_2, spec)
    x1 = torch.from_numpy(normalise_layers(g1))[None]
    x2 = torch.from_numpy(normalise_layers(g2))[None]
    fw, bw = dis_flow(PairInputs(f1, f2, g1, g2, x1, x2, spec))
    fw, bw = fw[0].numpy(), bw[0].numpy()
    w = occupancy(g1) * consistency_weights(fw, bw) * obstacle_cells(g1)
    ex = extract_motions(fw, w.astype(np.float32), spec, depth=depth, config=ADAPTIVE)
    return ex, [_summary(lv, ex[0], spec) for lv in ex[1:]]


def camera_depth_noise(points_1, points_2, calib_path, *, scale: float = 0.5) -> dict:
    """The depth test's noise on a real pair (module docstring): robust sigma, the
    adaptive threshold, the share of scanned non-ground pixels above it."""
    from flowcore.camera.extract import ADAPTIVE_CAMERA as C
    from flowcore.camera.odometry import camera_motion_from_lidar
    from flowcore.extract.adaptive import adaptive_threshold
    from flowcore.extract.camera_depth import (
        depth_change_residual,
        rigid_flow,
        scan_depth_image,
        scan_ground_image,
    )
    from flowcore.kitti.calib import read_tracking_calib
    from flowcore.teacher.odometry import pair_motion

    calib = read_tracking_calib(calib_path)
    K = np.asarray(calib.P2, np.float64)[:, :3].copy()
    K[:2] *= scale
    shape = (int(round(375 * scale)), int(round(1242 * scale)))
    Tc = calib.T_cam2_from_lidar
    T = camera_motion_from_lidar(pair_motion(points_1, points_2), Tc)
    d1 = scan_depth_image(points_1, Tc, K, shape)
    d2 = scan_depth_image(points_2, Tc, K, shape)
    ground = scan_ground_image(points_1, Tc, K, shape)
    flow = rigid_flow(d1, K, T[:3, :3], T[:3, 3])
    res = depth_change_residual(flow, d1, d2, K, T[:3, :3], T[:3, 3])
    r = res[np.isfinite(res)]
    sigma = float(1.4826 * np.median(r))
    thr = adaptive_threshold(
        sigma, k=C.mad_k, floor=C.depth_threshold_rel, ceil=C.depth_threshold_ceil_rel
    )
    above = np.isfinite(res) & (res > thr) & ~ground
    return {
        "ego_t_cam_m": [round(float(v), 3) for v in T[:3, 3]],
        "pixels_with_depth": int(np.isfinite(res).sum()),
        "sigma_rel": round(sigma, 5),
        "threshold_rel": round(float(thr), 4),
        "p90_rel": round(float(np.percentile(r, 90)), 4),
        "non_ground_above_threshold": round(float(above.sum() / max((~ground).sum(), 1)), 4),
    }


def _summary(lv, ego, spec) -> dict:
    rows, cols = np.nonzero(lv.mask)
    xy = spec.colrow_to_xy(np.stack([cols, rows], axis=1).astype(np.float64))
    rel = lv.relative_to(ego)
    spread = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov(xy.T)), 0.0))
    return {
        "level": lv.index,
        "cells": int(lv.n_cells),
        "centroid_xy_m": [round(float(v), 2) for v in xy.mean(0)],
        "relative_t_m": [round(float(v), 3) for v in rel[:2, 2]],
        "spread_m": [round(float(v), 2) for v in spread[::-1]],
        "elongation": round(float(spread[1] / max(spread[0], 1e-6)), 1),
    }


def _crop(rgb: np.ndarray, spec, view_m: float) -> np.ndarray:
    n = int(round(view_m / spec.cell_m))
    c = spec.size // 2
    return rgb[c - n // 2 : c + n // 2, c - n // 2 : c + n // 2]


def main(argv: list[str] | None = None) -> int:
    from flowcore.extract.render import levels_to_rgb
    from flowcore.fileio import atomic_write_bytes
    from flowcore.grid.spec import GridSpec
    from flowcore.kitti.velodyne import read_velodyne_bin
    from flowcore.viz.png import encode_png

    p = argparse.ArgumentParser(prog="python -m flowcore.extract.real_scans")
    p.add_argument("scan_dir", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--depth", type=int, default=6)
    p.add_argument("--view", type=float, default=30.0, help="central metres drawn")
    p.add_argument("--json", action="store_true")
    p.add_argument("--camera-calib", type=Path, default=None, help="KITTI tracking calib")
    args = p.parse_args(argv)
    scans = sorted(args.scan_dir.glob("*.bin"))
    if len(scans) < 2:
        print(f"error: fewer than 2 scans (*.bin) in {args.scan_dir}", file=sys.stderr)
        return 2
    spec = GridSpec()
    args.out.mkdir(parents=True, exist_ok=True)
    pts = [read_velodyne_bin(s) for s in scans]
    out = []
    for k in range(len(pts) - 1):
        ex, levels = pair_extraction(pts[k], pts[k + 1], spec, depth=args.depth)
        png = args.out / f"real_scan_pair{k}_dis.png"
        rgb = np.ascontiguousarray(_crop(levels_to_rgb(ex), spec, args.view))
        atomic_write_bytes(png, encode_png(rgb, compression=6))
        rec = {
            "pair": [scans[k].name, scans[k + 1].name],
            "sigma_cells": ex.sigma_cells,
            "threshold_cells": ex.threshold_cells,
            "ego_t_m": [round(float(v), 3) for v in ex[0].t_m],
            "ego_yaw_deg": round(float(ex[0].yaw_deg), 3),
            "levels": levels,
            "stop_reason": ex.stop_reason,
            "png": str(png),
        }
        if args.camera_calib is not None:
            rec["camera_depth_noise"] = camera_depth_noise(pts[k], pts[k + 1], args.camera_calib)
        out.append(rec)
        if not args.json:
            print(json.dumps(rec))
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
