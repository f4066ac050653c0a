"""Scores of a camera extraction against the twin's per-pixel ground truth.

As the grid's :mod:`flowcore.extract.evaluate`, on the pixels the extraction was asked to
explain (``CameraExtraction.weighted``):

- level 0 against the static pixels (``CameraGT.moving_mask`` 1: the static world, the
  sky and parked agents) and the true ego motion T_cam_2_from_1;
- level k >= 1 against the agent (``instance_id`` > 0) of highest IoU, and that agent's
  true motion (:func:`flowcore.camera.truth.agent_camera_motions`).

Motion errors: ``rot_err_deg`` (angle of R^T R_gt) and ``t_dir_err_deg`` (angle between
the unit t and the true translation; None where the true translation is below 1 mm, e.g.
an agent driving along with the ego).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from flowcore.camera.extract import CameraExtraction
from flowcore.camera.odometry import direction_error_deg, rotation_error_deg
from flowcore.frame import CameraGT

_MIN_T_M = 1e-3


@dataclass(frozen=True)
class CameraLevelScore:
    """Attributes:
    index: the level.
    gt_instance: 0 (static pixels) for level 0, the best-overlapping agent id for the
        others, None when the level overlaps no agent.
    gt_iou: IoU of the level's mask with the target's pixels (0.0 when no overlap).
    gt_moving: whether the target agent moves (most of its pixels are moving).
    rot_err_deg, t_dir_err_deg: motion errors (module docstring); None where the true
        motion is unknown.
    static_fraction: fraction of the level's pixels that are static in the ground truth.
    """

    index: int
    gt_instance: int | None
    gt_iou: float
    gt_moving: bool | None
    rot_err_deg: float | None
    t_dir_err_deg: float | None
    static_fraction: float

    def as_dict(self) -> dict:
        return asdict(self)


def _errors(lvl, T_gt: np.ndarray | None) -> tuple[float | None, float | None]:
    if T_gt is None:
        return None, None
    rot = rotation_error_deg(lvl.R, T_gt[:3, :3])
    t = T_gt[:3, 3]
    return rot, (direction_error_deg(lvl.t_unit, t) if np.linalg.norm(t) > _MIN_T_M else None)


def score_camera_levels(
    extraction: CameraExtraction,
    gt: CameraGT,
    *,
    ego_motion: np.ndarray | None = None,
    agent_motions: dict[int, np.ndarray] | None = None,
) -> list[CameraLevelScore]:
    """One :class:`CameraLevelScore` per level.

    Args:
        extraction: the levels, on the image of ``gt``.
        gt: the camera ground truth of frame 1.
        ego_motion: (4, 4) true T_cam_2_from_1 (level 0's motion error).
        agent_motions: instance id -> (4, 4) true T_cam_2_from_1 of its points.
    """
    if gt.instance_id.shape != extraction.shape:
        raise ValueError(
            f"ground truth {gt.instance_id.shape} and levels {extraction.shape} differ"
        )
    motions = agent_motions or {}
    valid = extraction.weighted
    static = valid & (gt.moving_mask > 0)
    inst = np.where(valid, gt.instance_id, -1).astype(np.int64)
    n_ids = int(inst.max()) + 2
    area = np.bincount(inst.ravel() + 1, minlength=n_ids)
    moving_area = np.bincount(inst[valid & ~static] + 1, minlength=n_ids)
    scores = []
    for lvl in extraction:
        n = max(lvl.n_cells, 1)
        static_frac = float((lvl.mask & static).sum() / n)
        if lvl.index == 0:
            iou = float((lvl.mask & static).sum() / max((lvl.mask | static).sum(), 1))
            rot, tdir = _errors(lvl, ego_motion)
            scores.append(CameraLevelScore(0, 0, iou, False, rot, tdir, static_frac))
            continue
        inter = np.bincount(inst[lvl.mask] + 1, minlength=n_ids)
        inter[:2] = 0  # unweighted pixels and the static world are no agent
        iou_k = inter / np.maximum(area + lvl.n_cells - inter, 1)
        best = int(np.argmax(iou_k))
        if inter[best] == 0:
            scores.append(CameraLevelScore(lvl.index, None, 0.0, None, None, None, static_frac))
            continue
        k = best - 1
        rot, tdir = _errors(lvl, motions.get(k))
        moving = bool(2 * moving_area[best] > area[best])
        scores.append(
            CameraLevelScore(lvl.index, k, float(iou_k[best]), moving, rot, tdir, static_frac)
        )
    return scores
