"""PairResult, Boxes and trajectories as the JSON bodies of :mod:`app.schemas` (no maths)."""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np

from app.schemas import (
    BoxDropOut,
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
from app.views import available_views, view_info
from flowcore.conventions import yaw_of
from flowcore.eval.propagation import box_support
from flowcore.frame import Boxes
from flowcore.pipeline import PairResult

NUMBERS_LOSSES = (
    "the objective's terms on the full-resolution (up-sampled) flow of the whole grid, one "
    "level with weight 1, in eval mode (flowcore.losses.analyse_pair)"
)


def finetune_terms_definition(pipeline) -> str:
    """What a finetune job's ``terms_before`` / ``terms_after`` are for ``pipeline``."""
    w = pipeline.loss_config.pyramid_weights
    tiles = (
        f", over {pipeline.tile_cells}-cell tiles each with its own rigid fit"
        if pipeline.tile_cells is not None
        else ""
    )
    return (
        f"the training objective (flowcore.losses.compute_losses): each term summed over the "
        f"network's output pyramid, finest level first, level l weighted by pyramid_weights[l] "
        f"= {', '.join(f'{x:g}' for x in w)} (levels beyond weigh 0){tiles}, in train mode; "
        f"so it is roughly the sum of the used weights (up to {sum(w):g}) times the Numbers "
        f"panel's losses, which are {NUMBERS_LOSSES}"
    )


def views_token(model_version: int, loss_config) -> str:
    """What a pair's views depend on: the model and the loss settings, of the weights only
    whether each is on (their size changes the losses, never the flow or the masks:
    flowcore.losses.objective switches a term's gradient on w > 0, nothing else)."""
    if loss_config is None:
        return f"m{model_version}"
    on = {
        f.name: float(getattr(loss_config, f.name) > 0)
        for f in dataclasses.fields(loss_config)
        if f.name.startswith("w_")
    }
    key = repr(dataclasses.replace(loss_config, **on))
    return f"m{model_version}-{zlib.crc32(key.encode()):08x}"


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
    loss_config=None,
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
        view_notes={
            k: v["note"]
            for k, v in view_info(result.spec, loss_config).items()
            if "note" in v and k in result.views()
        }
        if loss_config is not None
        else {},
        views_token=views_token(model_version, loss_config),
        losses_definition=NUMBERS_LOSSES,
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


def box_drops(result: PairResult) -> tuple[list[BoxDropOut], list[BoxDropOut]]:
    """(dropped, notes): frame i-1's boxes that were not propagated (centre off the grid),
    and the propagated ones that moved on weak support (no occupied cell, no cell)."""
    boxes, spec = result.boxes_last, result.spec
    sup = box_support(boxes, result.occupancy_1, spec)
    half = spec.extent_m / 2
    dropped, notes = [], []
    for k in range(len(boxes)):
        c = [finite(v) for v in boxes.centre_lidar[k]]
        common = {
            "track_id": int(boxes.track_id[k]),
            "cls": str(boxes.cls[k]),
            "centre_lidar": c,
            "cells": int(sup.cells[k]),
            "occupied_cells": int(sup.occupied[k]),
        }
        x, y = float(boxes.centre_lidar[k, 0]), float(boxes.centre_lidar[k, 1])
        if not sup.on_grid[k]:
            dropped.append(
                BoxDropOut(
                    **common,
                    reason="off_grid",
                    detail=f"centre at x {x:.1f} m, y {y:.1f} m is off the grid "
                    f"(|x|, |y| < {half:g} m): no flow there to move it",
                )
            )
        elif sup.cells[k] == 0:
            notes.append(
                BoxDropOut(**common, reason="no_cell", detail="no cell under the box: not moved")
            )
        elif sup.occupied[k] == 0:
            notes.append(
                BoxDropOut(
                    **common,
                    reason="no_occupied_cell",
                    detail=f"no reflection in its {int(sup.cells[k])} cells: moved by the "
                    "mean flow of its empty cells",
                )
            )
    return dropped, notes


def track_out(track: Track) -> TrackOut:
    return TrackOut(
        frames=[int(i) for i in track.frames],
        positions=[[finite(v) for v in p] for p in track.positions],
        yaw_rad=[finite(v) for v in track.yaw_rad],
    )


def job_out(job, *, terms_definition: str = "") -> JobOut:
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
        phase=getattr(job, "phase", None),
        terms_definition=terms_definition,
    )
