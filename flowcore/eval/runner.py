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

Without ground truth the metrics that need it are null and ``notes`` says why: a KITTI
sequence without poses (odometry 11-21, a user's drive) has no ARE / ATE / RPE; KISS-ICP is
then run even without ``--baselines`` and every flow row gets ``vs_kiss_icp``, its
trajectory against KISS-ICP's (:func:`flowcore.eval.rows.agreement_metrics`). Only the twin
has flow ground truth (EPE, moving IoU, the ``gt_flow`` row); IoU needs labelled boxes.

The rows, their scoring and the table are :mod:`flowcore.eval.rows`, shared with the
camera rows (:mod:`flowcore.eval.camera_runner`).
"""

from __future__ import annotations

import numpy as np
import torch

from flowcore.eval.baselines import FLOW_BASELINES
from flowcore.eval.rows import (
    MethodAccumulator,
    agreement_metrics,
    method_row,
    no_poses_note,
    progress_bar,
    trajectory_metrics,
)
from flowcore.frame import Sequence
from flowcore.pipeline import FlowFn, FlowPipeline


def evaluate(
    seq: Sequence,
    pipeline: FlowPipeline,
    *,
    frames: range,
    baselines: bool = False,
    progress: bool = True,
    kiss_icp: bool = True,
    teacher: bool = True,
    reference: FlowPipeline | None = None,
) -> dict:
    """Rows for the model (and the baselines, the label-free teacher among them) over
    pairs within ``frames``.

    ``reference``: a second pipeline for the same network (PyTorch eager fp32, say) run on
    the same pairs as the row ``model_reference``; the result then holds
    ``reference_agreement`` (:func:`reference_agreement`): the rows' relative differences
    and the flows' largest and mean difference in cells."""
    if len(frames) < 2:
        raise ValueError(f"need at least two frames, got {frames}")
    methods: dict[str, FlowFn | None] = {"model": None}
    raw: dict = {}  # the model row's network flows ("fw", "bw") and time ("ms") of the pair
    if pipeline.refine != "none":
        # the same network flows without the refinement (flowcore.refine), from the model
        # row's pair: no second network run
        methods["network"] = lambda inputs: (raw["fw"], raw["bw"])
    if baselines:
        methods.update(
            {
                k: v
                for k, v in FLOW_BASELINES.items()
                if k != "gt_flow" or seq.frame(frames.start).gt is not None
            }
        )
        if teacher and _has_kiss_icp():
            from flowcore.teacher import SEARCH_LABELS

            methods["teacher"] = _teacher_fn(seq, frames)
            methods["teacher_search"] = _teacher_fn(seq, frames, SEARCH_LABELS)
    if reference is not None:
        methods["model_reference"] = _pipeline_fn(reference)
    flow_diff = {"max": 0.0, "sum": 0.0, "n": 0}
    accs = {name: MethodAccumulator(name) for name in methods}
    frame_prev, grid_prev = seq.frame(frames.start), None
    # the scan before each pair's first, for the refinement's walkers (flowcore.refine): a
    # pair's result does not depend on where the range starts
    grid_before = pipeline.previous_grid(seq.frame(frames.start - 1) if frames.start > 0 else None)
    # The bar is closed on errors too, so it is not redrawn after the error message.
    with progress_bar(progress, len(frames) - 1, "eval") as bar:
        for i in range(frames.start, frames.stop - 1):
            frame_next = seq.frame(i + 1)
            grid_next = None
            for name, fn in methods.items():  # every method sees the same two grids
                r = pipeline.run(
                    frame_prev,
                    frame_next,
                    grid_1=grid_prev,
                    grid_2=grid_next,
                    flow_fn=fn,
                    grid_0=grid_before,
                )
                ms = r.timings_ms["inference"] + r.timings_ms.get("refine", 0.0)
                if name == "network":
                    ms = raw["ms"]  # the model row's network time (the flows are reused)
                accs[name].add(r, ms)
                grid_prev, grid_next = r.grid_1, r.grid_2
                if name == "model":
                    model_flow, raw["ms"] = r.flow_fw, r.timings_ms["inference"]
                    raw["fw"] = torch.from_numpy(r.flow_fw)[None]
                    raw["bw"] = torch.from_numpy(r.flow_bw)[None]
                elif name == "model_reference":
                    d = np.abs(r.flow_fw - model_flow)
                    flow_diff["max"] = max(flow_diff["max"], float(d.max()))
                    flow_diff["sum"] += float(d.mean())
                    flow_diff["n"] += 1
            grid_before = grid_prev
            frame_prev, grid_prev = frame_next, grid_next
            bar.update(1)
    rows = [
        method_row(acc, trajectory_metrics(seq, frames, acc.motions), with_flow=True)
        for acc in accs.values()
    ]
    notes = _ground_truth_notes(seq, frames, rows)
    # without poses, KISS-ICP's trajectory is what the others are set beside
    if kiss_icp and (baselines or not seq.has_poses):
        row, kiss_motions = _kiss_icp_row(seq, frames, progress=progress)
        rows.append(row)
        if not seq.has_poses:
            for r, acc in zip(rows, accs.values(), strict=False):
                r["vs_kiss_icp"] = (
                    None
                    if kiss_motions is None
                    else agreement_metrics(frames, acc.motions, kiss_motions)
                )
            if kiss_motions is None:
                notes.append(f"vs_kiss_icp is null: {row.get('note')}")
    out = {"rows": rows, "n_pairs": len(frames) - 1, "notes": notes}
    if reference is not None:
        by_name = {r["method"]: r for r in rows}
        out["reference_agreement"] = reference_agreement(
            by_name["model"], by_name["model_reference"], flow_diff
        )
        out["reference_agreement"]["reference_runtime"] = reference.runtime_info()
        out["reference_agreement"]["reference_tile_cells"] = reference.tile_cells
    return out


# eval rows an approximation (another runtime, a lower precision) is held to, relative to
# the fp32 PyTorch rows (issue 19)
AGREEMENT_KEYS = ("are_1e3_deg_per_m", "ate_pct", "iou_pct")
AGREEMENT_TOLERANCE = 0.02


def reference_agreement(row: dict, ref: dict, flow_diff: dict) -> dict:
    """|row - ref| / |ref| for ARE, ATE and IoU, whether each is within 2 %, the time
    ratio, and the flows' max / mean absolute difference (cells, forward flow, all pairs)."""
    rel = {}
    for k in AGREEMENT_KEYS:
        a, b = row.get(k), ref.get(k)
        rel[k] = None if a is None or b is None else abs(a - b) / max(abs(b), 1e-12)
    known = [v for v in rel.values() if v is not None]
    ms, ms_ref = row.get("ms_per_pair"), ref.get("ms_per_pair")
    return {
        "relative_difference": rel,
        "tolerance": AGREEMENT_TOLERANCE,
        "within_tolerance": all(v <= AGREEMENT_TOLERANCE for v in known) if known else None,
        "flow_max_abs_diff_cells": flow_diff["max"],
        "flow_mean_abs_diff_cells": flow_diff["sum"] / flow_diff["n"] if flow_diff["n"] else None,
        "ms_per_pair": ms,
        "reference_ms_per_pair": ms_ref,
        "ratio_reference_over_model_ms": None if not ms or not ms_ref else ms_ref / ms,
    }


def _pipeline_fn(pipeline: FlowPipeline) -> FlowFn:
    """A flow method that runs ``pipeline``'s network (tiles and runtime included)."""

    def fn(inputs):
        fw, backward = pipeline.network_flows(inputs.x1, inputs.x2, inputs.grid_1, inputs.grid_2)
        return fw, backward.get()

    fn.network_flow = True  # refined like the model row (FlowPipeline.refine)
    return fn


def _has_kiss_icp() -> bool:
    """The teacher's odometry needs kiss-icp (the test and bench extras install it)."""
    import importlib.util

    return importlib.util.find_spec("kiss_icp") is not None


def _teacher_fn(seq: Sequence, frames: range, labels=None) -> FlowFn:
    """The label-free teacher (:mod:`flowcore.teacher`; ``labels``: its
    :class:`~flowcore.teacher.TeacherConfig`, default the defaults) as a flow method; its
    KISS-ICP registration over ``frames`` runs once (cached), its time per pair is the
    labels'."""
    from flowcore.teacher import TeacherConfig, teacher_flow_fn

    return teacher_flow_fn(seq, frames, labels if labels is not None else TeacherConfig())


def _ground_truth_notes(seq: Sequence, frames: range, rows: list[dict]) -> list[str]:
    """Why the metrics that need ground truth are null (DESIGN.md: a ``notes`` reason)."""
    notes = []
    if not seq.has_poses:
        notes.append(no_poses_note(seq))
    if seq.frame(frames.start).gt is None:
        notes.append(
            "epe_static, epe_moving and moving_iou_pct are null and there is no gt_flow row: "
            "no per-point flow ground truth (only the synthetic twin has it)"
        )
    if all(r["n_boxes"] in (0, None) for r in rows):
        notes.append("iou_pct is null: no labelled boxes in these frames to propagate")
    return notes


def _kiss_icp_row(
    seq: Sequence, frames: range, *, progress: bool
) -> tuple[dict, list[np.ndarray] | None]:
    """KISS-ICP (its default config) on the same scans: odometry only. Returns its row and
    its per-pair motions (None when it could not run)."""
    from flowcore.eval.trajectory import relative_motions
    from flowcore.teacher.odometry import register

    acc = MethodAccumulator("kiss_icp")
    try:
        with progress_bar(progress, len(frames), "kiss-icp") as bar:
            poses, acc.ms = register(
                (seq.frame(i).points_lidar for i in frames), on_scan=bar.update
            )
    except ImportError:
        row = method_row(acc, {}, with_flow=False)
        row["note"] = "kiss-icp not installed (pip install kiss-icp)"
        return row, None
    if not np.isfinite(poses).all():
        row = method_row(acc, {}, with_flow=False)
        row["note"] = "kiss-icp produced non-finite poses"
        return row, None
    acc.motions = list(relative_motions(poses))
    row = method_row(acc, trajectory_metrics(seq, frames, acc.motions), with_flow=False)
    return row, acc.motions
