"""The rows of ``flowviz eval``: per-method accumulators, the row dict, trajectory scoring.

Shared by the grid runner (:mod:`flowcore.eval.runner`) and the camera runner
(:mod:`flowcore.eval.camera_runner`), so both modalities give the same row keys and score
their trajectories the same way:

- a method's per-pair motions ``T_2_from_1`` of the LIDAR frame (4 x 4, metres) are
  chained from the first frame's reference pose (:func:`flowcore.eval.trajectory.chain_poses`)
  and, when the sequence has a calibration, both trajectories are expressed as KITTI
  camera-0 poses (:func:`flowcore.eval.trajectory.lidar_to_cam0_poses`), as the devkit does;
- the KITTI metrics are :func:`flowcore.eval.odometry_metrics.compute_odometry_metrics`.

Row keys (DESIGN.md): ``method``, ``are_1e3_deg_per_m``, ``ate_pct``, ``iou_pct``,
``ms_per_pair``, ``epe_static``, ``epe_moving``, ``moving_iou_pct``, then ``ate_m``,
``rpe_m``, ``rpe_deg``, ``n_segments``, ``n_boxes``. A metric a method cannot give is None.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from flowcore.errors import FlowvizError
from flowcore.eval.odometry_metrics import compute_odometry_metrics
from flowcore.eval.propagation import tracking_iou
from flowcore.eval.trajectory import chain_poses, lidar_to_cam0_poses
from flowcore.frame import Sequence

if TYPE_CHECKING:
    from flowcore.pipeline import PairResult


@dataclass
class MethodAccumulator:
    """Per-pair numbers of one method; EPEs as (mean, count) to weight by pixels / cells."""

    name: str
    motions: list[np.ndarray] = field(default_factory=list)
    ious: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    epe_static: list[tuple[float, int]] = field(default_factory=list)
    epe_moving: list[tuple[float, int]] = field(default_factory=list)
    moving_iou: list[float] = field(default_factory=list)

    def add_pair(
        self,
        T_2_from_1: np.ndarray,
        ms: float,
        *,
        epe_static: tuple[float | None, int] = (None, 0),
        epe_moving: tuple[float | None, int] = (None, 0),
        moving_iou_pct: float | None = None,
    ) -> None:
        """One pair: its (4, 4) lidar motion, the method's time (ms) and, where ground
        truth exists, mean EPEs with their pixel / cell counts and the moving IoU in %."""
        self.motions.append(np.asarray(T_2_from_1, dtype=np.float64))
        self.ms.append(float(ms))
        if epe_static[0] is not None:
            self.epe_static.append((float(epe_static[0]), int(epe_static[1])))
        if epe_moving[0] is not None:
            self.epe_moving.append((float(epe_moving[0]), int(epe_moving[1])))
        if moving_iou_pct is not None:
            self.moving_iou.append(float(moving_iou_pct))

    def add(self, r: PairResult, ms: float) -> None:
        """One grid pair result (the pipeline's motion, box IoUs and flow metrics)."""
        m = r.metrics
        self.add_pair(
            r.T_2_from_1,
            ms,
            epe_static=(m.get("epe_static_m"), m.get("n_static", 0)),
            epe_moving=(m.get("epe_moving_m"), m.get("n_moving", 0)),
            moving_iou_pct=m.get("moving_iou_pct"),
        )
        _, per_box = tracking_iou(r.boxes_propagated, r.boxes_current)
        self.ious.extend(float(v) for v in per_box if np.isfinite(v))


def _weighted(pairs: list[tuple[float, int]]) -> float | None:
    n = sum(w for _, w in pairs)
    return None if n == 0 else float(sum(v * w for v, w in pairs) / n)


def method_row(
    acc: MethodAccumulator, odo: dict, *, with_flow: bool, with_boxes: bool = True
) -> dict:
    """The JSON row of one method from its accumulator and its odometry metrics.

    ``with_flow`` False (an odometry-only method) nulls the flow and box columns;
    ``with_boxes`` False (the camera rows: no box propagation) nulls ``iou_pct`` and
    ``n_boxes`` only.
    """
    r = odo.get("r_err_deg_per_m")
    boxes = with_flow and with_boxes
    return {
        "method": acc.name,
        "are_1e3_deg_per_m": None if r is None else 1000.0 * r,
        "ate_pct": odo.get("t_err_pct"),
        "iou_pct": (100.0 * float(np.mean(acc.ious))) if (boxes and acc.ious) else None,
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
        "n_boxes": len(acc.ious) if boxes else None,
    }


def no_poses_note(seq: Sequence) -> str:
    """Why a sequence without poses has no ground-truth trajectory metrics."""
    try:
        seq.poses()
    except FlowvizError as exc:
        reason = str(exc)
    else:  # pragma: no cover - a sequence that says it has none but gives them
        reason = "the sequence has no poses"
    return (
        "are_1e3_deg_per_m, ate_pct, ate_m, rpe_m, rpe_deg and n_segments are null: no "
        f"ground-truth poses ({reason}); vs_kiss_icp compares each trajectory with KISS-ICP's"
    )


def trajectory_metrics(seq: Sequence, frames: range, motions: list[np.ndarray]) -> dict:
    """KITTI metrics of the trajectory chained from ``motions`` (one (4, 4) lidar
    ``T_{i+1}_from_i`` per consecutive pair of ``frames``) against ``seq.poses()``;
    empty (every metric null) for a sequence without poses (:func:`no_poses_note`)."""
    if not seq.has_poses:
        return {}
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


def agreement_metrics(
    frames: range, motions: list[np.ndarray], reference_motions: list[np.ndarray]
) -> dict:
    """The trajectory of ``motions`` against that of ``reference_motions`` (KISS-ICP's on a
    sequence without poses), both chained from the identity in the lidar frame of
    ``frames.start``: ``ate_m``, ``rpe_m``, ``rpe_deg``, ``t_err_pct``,
    ``r_err_deg_per_m`` and ``n_segments`` (drift needs 100 m of reference path)."""
    idx = np.arange(frames.start, frames.stop)
    ref = chain_poses(np.stack(reference_motions), np.eye(4))
    est = chain_poses(np.stack(motions), np.eye(4))
    m = compute_odometry_metrics(idx, ref, idx, est)
    keys = ("ate_m", "rpe_m", "rpe_deg", "t_err_pct", "r_err_deg_per_m", "n_segments")
    return {k: m.get(k) for k in keys}


def progress_bar(progress: bool, total: int, desc: str):
    """A tqdm bar on stderr (stdout holds the JSON); disabled when ``progress`` is False."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="pair", file=sys.stderr, disable=not progress)


def format_table(rows: list[dict], *, epe_unit: str = "m") -> str:
    """Readable table of the rows (None shown as '-'); ``epe_unit`` labels the EPE columns."""
    cols = [
        ("method", "method", "{}"),
        ("ARE 1e-3deg/m", "are_1e3_deg_per_m", "{:.1f}"),
        ("ATE %", "ate_pct", "{:.2f}"),
        ("IoU %", "iou_pct", "{:.2f}"),
        ("ms", "ms_per_pair", "{:.1f}"),
        (f"EPE st {epe_unit}", "epe_static", "{:.3f}"),
        (f"EPE mv {epe_unit}", "epe_moving", "{:.3f}"),
        ("mov IoU %", "moving_iou_pct", "{:.1f}"),
    ]
    lines = [" | ".join(h for h, _, _ in cols)]
    for r in rows:
        lines.append(" | ".join("-" if r.get(k) is None else f.format(r[k]) for _, k, f in cols))
    return "\n".join(lines)


def compare_to_baselines(rows: list[dict], *, model: str = "model") -> list[dict]:
    """The model row against every other row with odometry, side by side.

    Per other row: ``are_ratio`` and ``ate_ratio`` (model / that row: below 1 = the model
    is better), ``iou_points`` (model - that row, percentage points: above 0 = better),
    each None where either side lacks the metric, and ``beats`` (every available metric
    better; None when none is). Empty when there is no model row.
    """
    by_name = {r["method"]: r for r in rows}
    m = by_name.get(model)
    if m is None:
        return []

    def ratio(key, other):
        a, b = m.get(key), other.get(key)
        return None if a is None or b is None or b == 0 else a / b

    out = []
    for name, other in by_name.items():
        if name == model or other.get("ate_pct") is None:
            continue
        iou = (
            None
            if m.get("iou_pct") is None or other.get("iou_pct") is None
            else m["iou_pct"] - other["iou_pct"]
        )
        are, ate = ratio("are_1e3_deg_per_m", other), ratio("ate_pct", other)
        wins = [v < 1 for v in (are, ate) if v is not None] + ([iou > 0] if iou is not None else [])
        out.append(
            {
                "method": name,
                "are_ratio": are,
                "ate_ratio": ate,
                "iou_points": iou,
                "beats": all(wins) if wins else None,
            }
        )
    return out


def format_comparison(comparison: list[dict], *, model: str = "model") -> str:
    """Readable lines of :func:`compare_to_baselines` (ratios as 'x', IoU in points)."""

    def fmt(v, spec):
        return "-" if v is None else spec.format(v)

    lines = [f"{model} against | ARE ratio | ATE ratio | IoU points | beats all"]
    for c in comparison:
        beats = "-" if c["beats"] is None else ("yes" if c["beats"] else "no")
        lines.append(
            f"{c['method']} | {fmt(c['are_ratio'], '{:.2f}x')} | {fmt(c['ate_ratio'], '{:.2f}x')}"
            f" | {fmt(c['iou_points'], '{:+.1f}')} | {beats}"
        )
    return "\n".join(lines)
