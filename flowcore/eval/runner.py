"""``flowviz eval``: the paper's Table I row for the model and, on the same frames in the
same run, the baselines.

Per method and frame pair (i, i+1), i in [A, B-1): flow -> the pipeline's analysis (rigid
fit, masks, box propagation, flow errors) -> per-pair motion T_2_from_1, chained into a
trajectory and scored with the KITTI devkit metrics against the sequence's poses (in the
camera-0 frame when the sequence has a calibration, as the devkit does). Columns:

- ``are_1e3_deg_per_m``: devkit rotation drift x 1000 (paper's ARE, 1e-3 deg/m)
- ``ate_pct``: devkit translation drift in % (paper's ATE; not the RMSE ``ate_m``)
- ``iou_pct``: tracking IoU of propagated boxes, mean over all scored boxes of all pairs
- ``ms_per_pair``: median time of the method's flow estimate for one pair (both directions)
- ``epe_static`` / ``epe_moving`` (m), ``moving_iou_pct``: where ground truth exists
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from flowcore.eval.baselines import FLOW_BASELINES
from flowcore.eval.odometry_metrics import compute_odometry_metrics
from flowcore.eval.propagation import tracking_iou
from flowcore.eval.trajectory import chain_poses, lidar_to_cam0_poses
from flowcore.frame import Sequence
from flowcore.pipeline import FlowFn, FlowPipeline, PairResult


@dataclass
class MethodAccumulator:
    name: str
    motions: list[np.ndarray] = field(default_factory=list)
    ious: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    epe_static: list[tuple[float, int]] = field(default_factory=list)
    epe_moving: list[tuple[float, int]] = field(default_factory=list)
    moving_iou: list[float] = field(default_factory=list)

    def add(self, r: PairResult, ms: float) -> None:
        self.motions.append(r.T_2_from_1)
        self.ms.append(ms)
        _, per_box = tracking_iou(r.boxes_propagated, r.boxes_current)
        self.ious.extend(float(v) for v in per_box if np.isfinite(v))
        m = r.metrics
        if m.get("epe_static_m") is not None:
            self.epe_static.append((m["epe_static_m"], m["n_static"]))
        if m.get("epe_moving_m") is not None:
            self.epe_moving.append((m["epe_moving_m"], m["n_moving"]))
        if m.get("moving_iou_pct") is not None:
            self.moving_iou.append(m["moving_iou_pct"])


def _weighted(pairs: list[tuple[float, int]]) -> float | None:
    n = sum(w for _, w in pairs)
    return None if n == 0 else float(sum(v * w for v, w in pairs) / n)


def _row(acc: MethodAccumulator, odo: dict, *, with_flow: bool) -> dict:
    r = odo.get("r_err_deg_per_m")
    return {
        "method": acc.name,
        "are_1e3_deg_per_m": None if r is None else 1000.0 * r,
        "ate_pct": odo.get("t_err_pct"),
        "iou_pct": (100.0 * float(np.mean(acc.ious))) if (with_flow and acc.ious) else None,
        "ms_per_pair": float(np.median(acc.ms)) if acc.ms else None,
        "epe_static": _weighted(acc.epe_static) if with_flow else None,
        "epe_moving": _weighted(acc.epe_moving) if with_flow else None,
        "moving_iou_pct": float(np.mean(acc.moving_iou))
        if (with_flow and acc.moving_iou)
        else None,
        "ate_m": odo.get("ate_m"),
        "rpe_m": odo.get("rpe_m"),
        "rpe_deg": odo.get("rpe_deg"),
        "n_segments": odo.get("n_segments"),
        "n_boxes": len(acc.ious) if with_flow else None,
    }


def _odometry(seq: Sequence, frames: range, motions: list[np.ndarray]) -> dict:
    gt = seq.poses()[frames.start : frames.stop]
    est = chain_poses(np.stack(motions), gt[0])
    calib = getattr(seq, "calib", None)
    T_cam0_from_lidar = getattr(calib, "T_cam0_from_lidar", None)
    if T_cam0_from_lidar is not None:
        gt, est = (
            lidar_to_cam0_poses(gt, T_cam0_from_lidar),
            lidar_to_cam0_poses(est, T_cam0_from_lidar),
        )
    idx = np.arange(frames.start, frames.stop)
    return compute_odometry_metrics(idx, gt, idx, est)


def evaluate(
    seq: Sequence,
    pipeline: FlowPipeline,
    *,
    frames: range,
    baselines: bool = False,
    progress: bool = True,
    kiss_icp: bool = True,
) -> dict:
    """Rows for the model (and the baselines) over pairs within ``frames``."""
    if len(frames) < 2:
        raise ValueError(f"need at least two frames, got {frames}")
    methods: dict[str, FlowFn | None] = {"model": None}
    if baselines:
        methods.update(
            {
                k: v
                for k, v in FLOW_BASELINES.items()
                if k != "gt_flow" or seq.frame(frames.start).gt is not None
            }
        )
    accs = {name: MethodAccumulator(name) for name in methods}
    frame_prev, grid_prev = seq.frame(frames.start), None
    # The bar is closed on errors too, so it is not redrawn after the error message.
    with _bar(progress, len(frames) - 1, "eval") as bar:
        for i in range(frames.start, frames.stop - 1):
            frame_next = seq.frame(i + 1)
            grid_next = None
            for name, fn in methods.items():  # every method sees the same two grids
                r = pipeline.run(
                    frame_prev, frame_next, grid_1=grid_prev, grid_2=grid_next, flow_fn=fn
                )
                accs[name].add(r, r.timings_ms["inference"])
                grid_prev, grid_next = r.grid_1, r.grid_2
            frame_prev, grid_prev = frame_next, grid_next
            bar.update(1)
    rows = [_row(acc, _odometry(seq, frames, acc.motions), with_flow=True) for acc in accs.values()]
    if baselines and kiss_icp:
        rows.append(_kiss_icp_row(seq, frames, progress=progress))
    return {"rows": rows, "n_pairs": len(frames) - 1}


def _kiss_icp_row(seq: Sequence, frames: range, *, progress: bool) -> dict:
    """KISS-ICP (its default config) on the same scans: odometry only."""
    acc = MethodAccumulator("kiss_icp")
    try:
        from kiss_icp.config import load_config
        from kiss_icp.kiss_icp import KissICP
    except ImportError:
        row = _row(acc, {}, with_flow=False)
        row["note"] = "kiss-icp not installed (pip install kiss-icp)"
        return row
    odom = KissICP(load_config(None))
    poses = []
    no_timestamps = np.zeros(0)  # per-point times of zeros would make its deskewing divide by 0
    # its C++ core prints warnings on fd 1, which holds our JSON
    with _bar(progress, len(frames), "kiss-icp") as bar, _stdout_to_stderr():
        for i in frames:
            pts = seq.frame(i).points_lidar[:, :3].astype(np.float64)
            t0 = time.perf_counter()
            odom.register_frame(pts, no_timestamps)
            acc.ms.append(1000.0 * (time.perf_counter() - t0))
            poses.append(odom.last_pose.copy())
            bar.update(1)
    if not np.isfinite(np.stack(poses)).all():
        row = _row(acc, {}, with_flow=False)
        row["note"] = "kiss-icp produced non-finite poses"
        return row
    acc.motions = [np.linalg.inv(poses[k + 1]) @ poses[k] for k in range(len(poses) - 1)]
    return _row(acc, _odometry(seq, frames, acc.motions), with_flow=False)


@contextlib.contextmanager
def _stdout_to_stderr():
    """Point file descriptor 1 at stderr for the block (C/C++ libraries print there)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _bar(progress: bool, total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="pair", file=sys.stderr, disable=not progress)


def format_table(rows: list[dict]) -> str:
    """Readable table of the rows (None shown as '-')."""
    cols = [
        ("method", "method", "{}"),
        ("ARE 1e-3deg/m", "are_1e3_deg_per_m", "{:.1f}"),
        ("ATE %", "ate_pct", "{:.2f}"),
        ("IoU %", "iou_pct", "{:.2f}"),
        ("ms", "ms_per_pair", "{:.1f}"),
        ("EPE st m", "epe_static", "{:.3f}"),
        ("EPE mv m", "epe_moving", "{:.3f}"),
        ("mov IoU %", "moving_iou_pct", "{:.1f}"),
    ]
    lines = [" | ".join(h for h, _, _ in cols)]
    for r in rows:
        lines.append(" | ".join("-" if r.get(k) is None else f.format(r[k]) for _, k, f in cols))
    return "\n".join(lines)
