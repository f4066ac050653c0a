"""PairResult, Boxes and trajectories as the JSON bodies of :mod:`app.schemas` (no maths)."""

from __future__ import annotations

import numpy as np

from app.schemas import (
    BoxOut,
    JobOut,
    ResultOut,
    TrackOut,
    TransformOut,
    finite,
    finite_dict,
    matrix,
)
from app.trajectory import Track
from app.views import available_views
from flowcore.conventions import yaw_of
from flowcore.frame import Boxes
from flowcore.pipeline import PairResult

FLOW_GT_METRICS = ("epe_static_m", "epe_moving_m", "epe_all_m", "outlier_pct", "moving_iou_pct")


def metrics_note(result: PairResult, reference_note: str | None) -> str | None:
    """One sentence per group of metrics a pair lacks for want of ground truth: the flow
    errors (only the synthetic twin has per-point flow), the boxes' IoU (no labels on both
    frames), the reference motion (no poses)."""
    notes = []
    if "epe_static_m" not in result.metrics:
        notes.append(
            f"{', '.join(FLOW_GT_METRICS)} are absent: no per-point flow ground truth "
            "(only the synthetic twin has it)"
        )
    if result.metrics.get("iou_pct") is None:
        notes.append("iou_pct is null: no labelled boxes on both frames to propagate")
    if reference_note is not None:
        notes.append(f"no reference motion: {reference_note}")
    return "; ".join(notes) or None


def result_out(
    seq: str,
    result: PairResult,
    *,
    model_version: int,
    reference_T: np.ndarray | None,
    reference_note: str | None = None,
) -> ResultOut:
    T = result.T_2_from_1
    return ResultOut(
        seq=seq,
        frame=result.index_2,
        pair=(result.index_1, result.index_2),
        transform=TransformOut(
            T_2_from_1=matrix(T),
            yaw_deg=finite(np.degrees(yaw_of(T))),
            translation_m=[finite(v) for v in T[:3, 3]],
        ),
        reference_T_2_from_1=None if reference_T is None else matrix(reference_T),
        reference_note=reference_note,
        losses=finite_dict(result.losses),
        metrics=finite_dict(result.metrics),
        metrics_note=metrics_note(result, reference_note),
        timings_ms=finite_dict(result.timings_ms),
        views=available_views(result),
        model_version=model_version,
    )


def boxes_out(boxes: Boxes) -> list[BoxOut]:
    return [
        BoxOut(
            centre_lidar=[finite(v) for v in boxes.centre_lidar[k]],
            size_lwh=[finite(v) for v in boxes.size_lwh[k]],
            yaw_rad=finite(boxes.yaw_rad[k]),
            track_id=int(boxes.track_id[k]),
            cls=str(boxes.cls[k]),
        )
        for k in range(len(boxes))
    ]


def track_out(track: Track) -> TrackOut:
    return TrackOut(
        frames=[int(i) for i in track.frames],
        positions=[[finite(v) for v in p] for p in track.positions],
        yaw_rad=[finite(v) for v in track.yaw_rad],
    )


def job_out(job) -> JobOut:
    return JobOut(
        id=job.id,
        state=job.state,
        seq=job.seq,
        frame=job.frame,
        steps=job.settings.steps,
        lr=job.settings.lr,
        sigma_cells=job.settings.sigma_cells,
        progress=job.progress,
        steps_done=job.steps_done,
        terms_before=None if job.terms_before is None else finite_dict(job.terms_before),
        terms_after=None if job.terms_after is None else finite_dict(job.terms_after),
        curve=[finite_dict(c) for c in job.curve],
        rolled_back=job.rolled_back,
        reason=job.reason,
        error=job.error,
        model_version_before=job.model_version_before,
        model_version_after=job.model_version_after,
    )
