"""A camera extraction as JSON-ready dicts (the CLI's output), parallel to
:func:`flowcore.extract.report.extraction_record`.

Motions: R (3 x 3) and unit t of T_cam_2_from_1 (camera 2 of frame 1 -> camera 2 of frame
2, p2 = R p1 + t), the rotation angle, the five backend parameters (deg) and, for the
moving levels, the rotation relative to the ego's (R_0^T R_k). Level 0 also carries the
ego motion scaled by the reference translation norm, in the camera and the lidar frame.
Scores are null off the twin.
"""

from __future__ import annotations

import numpy as np
import torch

from flowcore.camera.evaluate import CameraLevelScore
from flowcore.camera.extract import CameraExtraction
from flowcore.camera.geometry import params_from_motion
from flowcore.camera.odometry import lidar_motion_from_camera, rotation_error_deg, scaled_transform
from flowcore.extract.render import level_colour_hex
from flowcore.extract.report import json_float, json_floats

MOTION_FRAME = "camera 2 of frame 1 -> camera 2 of frame 2 (p2 = R p1 + t, |t| = 1)"


def _params_deg(R: np.ndarray, t: np.ndarray) -> dict:
    p = params_from_motion(torch.from_numpy(R)[None], torch.from_numpy(t)[None])[0].numpy()
    names = ("roll", "pitch", "yaw", "t_pitch", "t_yaw")
    return {n: json_float(np.degrees(v)) for n, v in zip(names, p, strict=True)}


def camera_extraction_record(
    extraction: CameraExtraction,
    scores: list[CameraLevelScore] | None,
    *,
    mask_paths: list[str] | None = None,
    reference_norm_m: float | None = None,
    T_cam_from_lidar: np.ndarray | None = None,
) -> dict:
    """JSON-ready ``levels`` and the early-stop record.

    Args:
        extraction: the levels.
        scores: :func:`flowcore.camera.evaluate.score_camera_levels` or None.
        mask_paths: ``mask`` of each level (None when not given).
        reference_norm_m: |t| of the camera motion to scale level 0 with (None: unscaled).
        T_cam_from_lidar: (4, 4), for level 0's motion in the lidar frame.
    """
    ego = extraction[0]
    levels = []
    for k, lvl in enumerate(extraction):
        s = None if scores is None else scores[k]
        motion = {
            "frame": MOTION_FRAME,
            "R": json_floats(lvl.R),
            "t_unit": json_floats(lvl.t_unit),
            "rotation_deg": json_float(lvl.rotation_deg),
            "params_deg": _params_deg(lvl.R, lvl.t_unit),
            "relative_to_ego": None
            if lvl.index == 0
            else {
                "rotation_deg": json_float(
                    rotation_error_deg(lvl.relative_rotation(ego), np.eye(3))
                )
            },
        }
        if lvl.index == 0 and reference_norm_m is not None:
            T_cam = scaled_transform(lvl.R, lvl.t_unit, reference_norm_m)
            motion["scale_m"] = json_float(reference_norm_m)
            motion["T_cam_2_from_1"] = json_floats(T_cam)
            if T_cam_from_lidar is not None:
                motion["T_lidar_2_from_1"] = json_floats(
                    lidar_motion_from_camera(T_cam, T_cam_from_lidar)
                )
        levels.append(
            {
                "level": lvl.index,
                "motion": motion,
                "mask": None if mask_paths is None else mask_paths[k],
                "n_cells": lvl.n_cells,
                "n_inliers": lvl.n_inliers,
                "n_candidate_cells": lvl.n_candidate_cells,
                "mean_residual_px": json_float(lvl.mean_residual_px),
                "parallax_px": json_float(lvl.parallax_px),
                "colour": level_colour_hex(lvl.index),
                "gt_iou": None if s is None else s.gt_iou,
                "gt_instance": None if s is None else s.gt_instance,
                "gt_moving": None if s is None else s.gt_moving,
                "rot_err_deg": None if s is None else s.rot_err_deg,
                "t_dir_err_deg": None if s is None else s.t_dir_err_deg,
                "gt_static_fraction": None if s is None else s.static_fraction,
            }
        )
    return {
        "levels": levels,
        "stopped_early": extraction.stopped_early,
        "stop_reason": extraction.stop_reason,
        "n_weighted_cells": extraction.n_weighted_cells,
        "n_unexplained_cells": extraction.n_unexplained_cells,
    }
