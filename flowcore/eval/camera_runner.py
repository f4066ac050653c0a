"""``flowviz eval --modality camera``: the paper's camera odometry (Sec. IV) as Table I rows.

Per method and frame pair (i, i+1), i in [A, B-1), on the left colour camera (``image_2``):

1. optical flow of the pair, flow_2_from_1 (2, H, W) in pixels at frame i's pixels:
   ``camera_model`` / ``camera_model_fc`` = the trained camera frontend (the shipped
   ``camera.pt`` or ``network``; both directions, forward-backward consistency weights),
   ``camera_dis`` = OpenCV DIS (the same weights),
   ``camera_gt_flow`` = the twin's ground-truth optical flow (the upper bound; twin only);
2. the static pixels by the 8-point reference mask, the five-point motion of them, its
   unit t scaled by the reference translation norm of the sequence's poses (ground truth on
   the twin): :func:`flowcore.camera.static_mask.pair_odometry`. ``camera_model`` is the
   paper's pipeline: the backend's learned motion mask (from the images, the reference
   mask and the flow) picks the static pixels (m >= 0.5 of the weighted ones) for the
   five-point fit; ``camera_model_fc`` takes the backend's regressed rotation and unit
   translation themselves, scaled the same way (what the fully connected layer learned);
3. the camera motion moved into the lidar frame (T_lidar_2_from_1) and scored as the grid
   rows are (:mod:`flowcore.eval.rows`): chained from frame A's pose, expressed as KITTI
   camera-0 poses, KITTI devkit drift. The rows therefore compare with the grid rows.

Columns as the grid rows, with: ``iou_pct`` None (no box propagation from images);
``ms_per_pair`` the median time of the optical flow of a pair (DIS: both directions and
the consistency mask; GT: reading it), ``ms_odometry_per_pair`` that of step 2; image
rendering and loading are not timed. ``epe_static`` / ``epe_moving`` in PIXELS against the
twin's ground-truth flow on non-occluded pixels (finite ground truth, ``visible_next``),
split by its moving mask; ``moving_iou_pct`` the IoU of the reference mask's moving pixels
(m_ref < 0.5; the learned mask's for the model rows) with the ground-truth moving pixels
on those pixels. The model rows' ``ms_per_pair`` is the frontend's (both directions),
their ``ms_odometry_per_pair`` reference mask + backend + five-point. A pair whose flow gives
no fundamental or essential matrix (the ego standing still) counts the identity motion and
is counted in ``n_degenerate_pairs``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from flowcore.camera.flows import CameraPairFlow, camera_pair_flow
from flowcore.camera.odometry import reference_translation_norm
from flowcore.camera.pair import camera_gt_of, camera_of
from flowcore.camera.static_mask import StaticMask, pair_odometry
from flowcore.camera.truth import ego_lidar_motion
from flowcore.errors import DegenerateInputError, FlowvizError
from flowcore.eval.flow_metrics import flow_errors, moving_iou
from flowcore.eval.rows import MethodAccumulator, method_row, progress_bar, trajectory_metrics
from flowcore.frame import CameraGT, Frame, Sequence

# row name -> flow source of flowcore.camera.flows
CAMERA_METHODS: dict[str, str] = {
    "camera_model": "model",
    "camera_model_fc": "model",
    "camera_dis": "dis",
    "camera_gt_flow": "gt",
}
MODEL_ROWS = ("camera_model", "camera_model_fc")
CAMERA_UNITS = {
    "are_1e3_deg_per_m": "1e-3 deg/m",
    "ate_pct": "%",
    "ms_per_pair": "ms (optical flow of one pair)",
    "ms_odometry_per_pair": "ms (reference mask + five-point of one pair)",
    "epe_static": "px",
    "epe_moving": "px",
    "moving_iou_pct": "%",
}
NO_MODEL_NOTE = "no camera_model rows: this build ships no camera checkpoint (camera.pt)"


def _image(frame: Frame) -> np.ndarray:
    img = frame.image_2
    if img is None:
        raise FlowvizError(f"frame {frame.index}: no camera image (image_2)")
    return img


def _flow_scores(
    flow: CameraPairFlow, mask: StaticMask | None, gt: CameraGT
) -> tuple[tuple[float | None, int], tuple[float | None, int], float | None]:
    """(EPE static px, n), (EPE moving px, n), moving IoU % of one pair (module docstring)."""
    gt_flow = np.asarray(gt.flow, dtype=np.float64)
    valid = np.isfinite(gt_flow).all(0) & (gt.visible_next > 0)
    pred = np.nan_to_num(np.asarray(flow.flow, dtype=np.float64))
    # cell_m=1: the "cells" of flow_errors are this flow's own unit, pixels
    e = flow_errors(pred, np.nan_to_num(gt_flow), valid, gt.moving_mask, cell_m=1.0)
    iou = None if mask is None else moving_iou(mask.reference, gt.moving_mask, valid)
    return (
        (e.epe_static_cells, e.n_static),
        (e.epe_moving_cells, e.n_moving),
        None if iou is None else 100.0 * iou,
    )


@dataclass
class _CameraAccumulator(MethodAccumulator):
    ms_odometry: list[float] = field(default_factory=list)
    n_degenerate: int = 0


def _run_method(
    acc: _CameraAccumulator,
    source: str,
    pair: tuple[Frame, Frame],
    images: tuple[np.ndarray, np.ndarray],
    gt: CameraGT | None,
    norm_m: float,
) -> None:
    f1, f2 = pair
    K, T_cam_from_lidar = camera_of(f1)
    t0 = time.perf_counter()
    flow = camera_pair_flow(source, *images, gt, pair=(f1.index, f2.index))
    t1 = time.perf_counter()
    mask = None
    try:
        mask, odo = pair_odometry(flow, K, T_cam_from_lidar, reference_norm_m=norm_m)
        T = odo.T_lidar_2_from_1
    except DegenerateInputError:
        T = np.eye(4)
        acc.n_degenerate += 1
    acc.ms_odometry.append(1000.0 * (time.perf_counter() - t1))
    scores = ((None, 0), (None, 0), None) if gt is None else _flow_scores(flow, mask, gt)
    acc.add_pair(
        T, 1000.0 * (t1 - t0), epe_static=scores[0], epe_moving=scores[1], moving_iou_pct=scores[2]
    )


def _run_model(
    accs: dict[str, _CameraAccumulator],
    net,
    pair: tuple[Frame, Frame],
    images: tuple[np.ndarray, np.ndarray],
    gt: CameraGT | None,
    norm_m: float,
) -> None:
    """Both model rows of one pair from one frontend pass (module docstring)."""
    from flowcore.camera.odometry import (
        lidar_motion_from_camera,
        odometry_from_flow,
        scaled_transform,
    )
    from flowcore.camera.static_mask import learned_static_mask

    f1, f2 = pair
    K, T_cam_from_lidar = camera_of(f1)
    t0 = time.perf_counter()
    flow = camera_pair_flow("model", *images, gt, pair=(f1.index, f2.index), network=net)
    t1 = time.perf_counter()
    T_mask = T_fc = np.eye(4)
    try:
        learned = learned_static_mask(net, *images, flow)
    except DegenerateInputError:
        learned = None
        for name in MODEL_ROWS:
            accs[name].n_degenerate += 1
    if learned is not None:
        out = learned.backend
        T_cam = scaled_transform(out.R[0].numpy(), out.t_unit[0].numpy(), norm_m)
        T_fc = lidar_motion_from_camera(T_cam, T_cam_from_lidar)
        try:
            odo = odometry_from_flow(
                flow.flow, K, T_cam_from_lidar, reference_norm_m=norm_m, static_mask=learned.static
            )
            T_mask = odo.T_lidar_2_from_1
        except DegenerateInputError:
            accs["camera_model"].n_degenerate += 1
    ms_odo = 1000.0 * (time.perf_counter() - t1)
    scores = ((None, 0), (None, 0), None) if gt is None else _flow_scores(flow, learned, gt)
    for name, T in (("camera_model", T_mask), ("camera_model_fc", T_fc)):
        accs[name].ms_odometry.append(ms_odo)
        accs[name].add_pair(
            T,
            1000.0 * (t1 - t0),
            epe_static=scores[0],
            epe_moving=scores[1],
            moving_iou_pct=scores[2],
        )


def evaluate_camera(
    seq: Sequence,
    *,
    frames: range,
    baselines: bool = False,
    progress: bool = True,
    network=None,
) -> dict:
    """Camera odometry rows over the pairs within ``frames`` (module docstring).

    Args:
        network: a :class:`flowcore.camera.network.CameraNetwork` for the model rows;
            None: the shipped one, or no model rows (a note) where the build ships none.

    Returns:
        ``{"rows": [...], "n_pairs", "modality": "camera", "units", "notes", "checkpoint"}``.

    Raises:
        FlowvizError: the sequence has no camera calibration or image.
    """
    if len(frames) < 2:
        raise ValueError(f"need at least two frames, got {frames}")
    f1 = seq.frame(frames.start)
    camera_of(f1)  # no calibration: fail before any work
    has_gt = camera_gt_of(seq, f1.index) is not None
    notes = []
    if network is None:
        from flowcore.camera.network import load_default_camera_network

        try:
            network = load_default_camera_network()
        except FlowvizError:
            notes.append(NO_MODEL_NOTE)
    names = (list(MODEL_ROWS) if network is not None else []) + ["camera_dis"]
    if baselines:
        if has_gt:
            names.append("camera_gt_flow")
        else:
            notes.append("no 'camera_gt_flow' row: the sequence has no camera ground truth")
    accs = {name: _CameraAccumulator(name) for name in names}
    image_1 = _image(f1)
    with progress_bar(progress, len(frames) - 1, "eval camera") as bar:
        for i in range(frames.start, frames.stop - 1):
            f2 = seq.frame(i + 1)
            image_2 = _image(f2)
            gt = camera_gt_of(seq, i) if has_gt else None
            norm = reference_translation_norm(ego_lidar_motion(f1, f2), camera_of(f1)[1])
            if network is not None:
                _run_model(accs, network, (f1, f2), (image_1, image_2), gt, norm)
            for name, acc in accs.items():
                if name not in MODEL_ROWS:
                    _run_method(acc, CAMERA_METHODS[name], (f1, f2), (image_1, image_2), gt, norm)
            f1, image_1 = f2, image_2
            bar.update(1)
    rows = []
    for acc in accs.values():
        row = method_row(
            acc, trajectory_metrics(seq, frames, acc.motions), with_flow=True, with_boxes=False
        )
        row["ms_odometry_per_pair"] = float(np.median(acc.ms_odometry))
        row["n_degenerate_pairs"] = acc.n_degenerate
        row["flow"] = CAMERA_METHODS[acc.name]
        rows.append(row)
    if not has_gt:
        notes.append("epe_* and moving_iou_pct are null: no camera ground truth")
    notes.append(
        "scale: |t| of each pair from the sequence's poses (ground truth on the twin), "
        "as the paper scales its monocular odometry by the reference"
    )
    return {
        "rows": rows,
        "n_pairs": len(frames) - 1,
        "modality": "camera",
        "units": CAMERA_UNITS,
        "notes": notes,
        "checkpoint": None if network is None or network.path is None else str(network.path),
    }
