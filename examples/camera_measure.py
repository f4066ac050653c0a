"""Measure the camera pipeline's geometry on twin 09: epipolar errors, reference-mask IoU,
five-point odometry from ground-truth and DIS flow, and the recursive extraction.

    python examples/camera_measure.py              # 20 frames spread over twin 09
    python examples/camera_measure.py --frames 20 --json > out.json

Frames: ``--frames`` targets evenly spaced over [40, 1560]; a target where the ego stands
(|t| < 0.2 m per frame: no parallax, t unobservable) moves on to the next moving frame.
Images at the twin's default scale 0.5 (621 x 188). The figures of docs/camera_pipeline.md
come from this script.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from flowcore.camera import (
    CameraExtractConfig,
    direction_error_deg,
    dis_camera_flow,
    extract_camera_motions,
    fit_fundamental,
    five_point_motion,
    gt_camera_flow,
    reference_mask,
    rotation_error_deg,
    score_camera_levels,
)
from flowcore.camera.fundamental import dense_epipolar_error
from flowcore.camera.odometry import fundamental_np
from flowcore.camera.truth import agent_camera_motions, ego_camera_motion
from flowcore.conventions import invert_se3
from flowcore.sim.twin import open_twin

MIN_MOVING_PX = 200  # frames with fewer moving pixels give no mask IoU


def pick_frames(poses: np.ndarray, n: int, *, min_t_m: float = 0.2) -> list[int]:
    t = np.array(
        [
            np.linalg.norm((invert_se3(poses[i + 1]) @ poses[i])[:3, 3])
            for i in range(len(poses) - 1)
        ]
    )
    out = []
    for target in np.linspace(40, min(1560, len(t) - 1), n).round().astype(int):
        i = int(target)
        while i < len(t) - 1 and (t[i] < min_t_m or i in out):
            i += 1
        out.append(i)
    return out


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def measure_frame(seq, i: int) -> dict:
    f1, f2 = seq.frame(i), seq.frame(i + 1)
    K, T = f1.P2[:3, :3], ego_camera_motion(f1, f2)
    gt = seq.camera_gt(i)
    moving_gt = gt.moving_mask == 0
    F_true = fundamental_np(K, T[:3, :3], T[:3, 3])
    rec: dict = {
        "frame": i,
        "t_m": float(np.linalg.norm(T[:3, 3])),
        "moving_px": int(moving_gt.sum()),
    }

    t0 = time.perf_counter()
    dis = dis_camera_flow(seq.image(i), seq.image(i + 1))
    rec["dis_ms"] = 1000 * (time.perf_counter() - t0)
    fin = np.isfinite(gt.flow).all(0)
    w_dis = dis.weights > 0
    rec["dis_epe_median_px"] = float(
        np.median(np.linalg.norm(dis.flow - gt.flow, axis=0)[fin & w_dis])
    )
    rec["dis_weighted_fraction"] = float(w_dis.mean())

    for name, flow, valid in (("gt", gt.flow, fin), ("dis", dis.flow, w_dis & fin)):
        e = dense_epipolar_error(flow, F_true)
        st, mv = valid & ~moving_gt, valid & moving_gt
        rec[f"{name}_epi_static_median_px"] = float(np.median(e[st]))
        rec[f"{name}_epi_static_p90_px"] = float(np.percentile(e[st], 90))
        rec[f"{name}_epi_moving_median_px"] = float(np.median(e[mv])) if mv.sum() else None
        fit = fit_fundamental(flow, valid)
        out = valid & (reference_mask(fit.error_px) < 0.5)
        rec[f"{name}_refmask_iou"] = _iou(out, mv) if mv.sum() >= MIN_MOVING_PX else None
        rec[f"{name}_refmask_static_outlier_frac"] = float(out[st].mean())
        t0 = time.perf_counter()
        ef = five_point_motion(flow, K, valid)
        rec[f"{name}_5pt_ms"] = 1000 * (time.perf_counter() - t0)
        rec[f"{name}_rot_err_deg"] = rotation_error_deg(ef.R, T[:3, :3])
        rec[f"{name}_tdir_err_deg"] = direction_error_deg(ef.t_unit, T[:3, 3])
        # with the true static mask (what a perfect motion mask would give)
        ef = five_point_motion(flow, K, valid & ~moving_gt)
        rec[f"{name}_static_rot_err_deg"] = rotation_error_deg(ef.R, T[:3, :3])
        rec[f"{name}_static_tdir_err_deg"] = direction_error_deg(ef.t_unit, T[:3, 3])

    src = gt_camera_flow(gt)
    ex = extract_camera_motions(
        src.flow, K, src.weights, depth=4, config=CameraExtractConfig(inlier_threshold_px=0.1)
    )
    sc = score_camera_levels(
        ex,
        gt,
        ego_motion=T,
        agent_motions=agent_camera_motions(f1.boxes, f2.boxes, f1.T_cam2_from_lidar),
    )
    ids, counts = np.unique(gt.instance_id[moving_gt], return_counts=True)
    rec["movers_in_view"] = int((counts >= MIN_MOVING_PX).sum())
    rec["extract_levels"] = len(ex)
    rec["extract_movers_iou_gt_0_5"] = sum(1 for s in sc[1:] if s.gt_moving and s.gt_iou > 0.5)
    rec["extract_level0_iou"] = sc[0].gt_iou
    return rec


def _stats(rows: list[dict], key: str) -> dict | None:
    v = np.array([r[key] for r in rows if r.get(key) is not None], dtype=np.float64)
    if not len(v):
        return None
    return {
        "n": int(len(v)),
        "median": float(np.median(v)),
        "mean": float(v.mean()),
        "max": float(v.max()),
    }


def main(seq_id: str = "09", n_frames: int = 20, as_json: bool = False) -> dict:
    seq = open_twin(seq_id)
    frames = pick_frames(seq.poses(), n_frames)
    rows = []
    for i in frames:
        rows.append(measure_frame(seq, i))
        print(
            f"frame {i}: {json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in rows[-1].items()})}",
            file=sys.stderr,
        )
    keys = [k for k in rows[0] if k not in ("frame",)]
    summary = {k: _stats(rows, k) for k in keys}
    result = {"sequence": seq_id, "frames": frames, "rows": rows, "summary": summary}
    if as_json:
        print(json.dumps(result))
    else:
        for k, s in summary.items():
            if s is not None:
                print(
                    f"{k:36s} n={s['n']:2d} median {s['median']:.4g} mean {s['mean']:.4g} max {s['max']:.4g}"
                )
    return result


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seq", default="09")
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    main(a.seq, a.frames, a.json)
