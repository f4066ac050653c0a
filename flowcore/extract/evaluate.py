"""Scores of an extraction against the synthetic twin's ground truth.

Per level: the IoU of its mask with the ground-truth cells it best overlaps, and the error
of its motion against that target's true rigid motion. Only cells the extraction was
given a weight for count (``Extraction.weighted``): with the occupancy as weights that is
every valid cell.

- Level 0 is compared with the static cells (valid and not moving: the static world and
  parked agents, which move with it in the sensor's eyes) and with the true ego motion,
  the planar part (yaw, x, y) of ``GridGT.T_2_from_1``.
- Level k >= 1 is compared with the agent (instance id > 0 of ``GridGT.instance_id``) of
  the highest IoU, and with that agent's true motion: the rigid fit of its points in
  frame 1 to their true positions in frame 2 (``FrameGT.points_next_lidar``), both in
  lidar coordinates, so the same frame as the level's motion (frame 1 -> frame 2 lidar).

Errors: translation |t - t_gt| (m, at frame 1's lidar origin), rotation |yaw - yaw_gt|
(deg, wrapped), and the displacement error at the target's centroid (m): a small yaw error
moves t a lot for an object 20 m away while its cells hardly move differently.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from flowcore.errors import DegenerateInputError
from flowcore.extract.recursive import Extraction
from flowcore.frame import Frame
from flowcore.grid.gt import GridGT, rasterise_gt
from flowcore.grid.spec import GridSpec
from flowcore.losses.rigid import fit_rigid_2d_numpy


@dataclass(frozen=True)
class LevelScore:
    """Attributes:
    index: the level.
    gt_instance: 0 (static cells) for level 0, the best-overlapping agent id for the
        others, None when the level overlaps no agent.
    gt_iou: IoU of the level's mask with the target's cells (0.0 when no overlap).
    gt_moving: whether the target agent moves (its cells are mostly moving cells).
    t_err_m, yaw_err_deg, centroid_err_m: motion errors (module docstring); None where
        the target's true motion is unknown.
    static_fraction: fraction of the level's cells that are static in the ground truth.
    """

    index: int
    gt_instance: int | None
    gt_iou: float
    gt_moving: bool | None
    t_err_m: float | None
    yaw_err_deg: float | None
    centroid_err_m: float | None
    static_fraction: float

    def as_dict(self) -> dict:
        return asdict(self)


def gt_instance_motions(
    frame_1: Frame, ids: np.ndarray | None = None
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """True planar motion of each agent: id -> (R (2, 2), t (2,) m), p2 = R p1 + t.

    Fitted (flowcore.losses.fit_rigid_2d_numpy) to all the agent's points with a known
    next position, x, y in frame 1's lidar frame -> x, y in frame 2's. ``ids`` restricts
    the agents (default: every id > 0 of the frame). Agents with fewer than 3 such points
    or no rotation-fixing spread are left out.
    """
    gt = frame_1.gt
    if gt is None:
        raise ValueError(f"frame {frame_1.index} has no ground truth")
    inst = np.asarray(gt.instance_id)
    nxt = np.asarray(gt.points_next_lidar, dtype=np.float64)
    known = np.isfinite(nxt).all(axis=1)
    pts = np.asarray(frame_1.points_lidar, dtype=np.float64)
    wanted = np.unique(inst[inst > 0]) if ids is None else np.unique(ids)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for k in wanted:
        sel = known & (inst == k)
        if k <= 0 or sel.sum() < 3:
            continue
        try:
            out[int(k)] = fit_rigid_2d_numpy(pts[sel, :2], nxt[sel, :2])
        except DegenerateInputError:
            continue
    return out


def _planar(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    yaw = np.arctan2(T[1, 0], T[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]]), np.asarray(T[:2, 3], dtype=np.float64)


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _errors(R, t, R_gt, t_gt, centroid_m):
    dyaw = (_yaw(R) - _yaw(R_gt) + np.pi) % (2 * np.pi) - np.pi
    at_c = np.linalg.norm((R - R_gt) @ centroid_m + (t - t_gt))
    return float(np.linalg.norm(t - t_gt)), float(abs(np.degrees(dyaw))), float(at_c)


def _centroid_m(mask: np.ndarray, spec: GridSpec) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return spec.colrow_to_xy(np.array([[cols.mean(), rows.mean()]]))[0]


def score_levels(
    extraction: Extraction,
    gt: GridGT,
    spec: GridSpec,
    motions: dict[int, tuple[np.ndarray, np.ndarray]],
) -> list[LevelScore]:
    """One :class:`LevelScore` per level of ``extraction`` (on ``gt``'s grid ``spec``).

    Args:
        extraction: the levels, on the grid of ``gt``.
        gt: :func:`rasterise_gt` of the pair, with ``instance_id`` (and ``T_2_from_1`` for
            level 0's motion error).
        spec: the grid.
        motions: :func:`gt_instance_motions` of frame 1.
    """
    if gt.instance_id is None:
        raise ValueError("GridGT has no instance_id (rasterise it with flowcore.grid.gt)")
    if gt.instance_id.shape != extraction.shape:
        raise ValueError(
            f"ground truth {gt.instance_id.shape} and levels {extraction.shape} differ"
        )
    # scored on the cells the extraction was asked to explain (the valid ones, for the
    # ground truth's own flow; the occupied or obstacle cells for the others)
    valid = (gt.valid > 0) & extraction.weighted
    static = valid & (gt.moving_mask > 0.5)
    inst = np.where(valid, gt.instance_id, -1).astype(np.int64)
    n_ids = int(inst.max()) + 2
    area = np.bincount(inst.ravel() + 1, minlength=n_ids)  # index id + 1 (0 = invalid)
    moving_area = np.bincount(inst[valid & ~static] + 1, minlength=n_ids)
    scores = []
    for lvl in extraction:
        n = max(lvl.n_cells, 1)
        static_frac = float((lvl.mask & static).sum() / n)
        if lvl.index == 0:
            target, k, moving = static, 0, False
            gt_motion = None if gt.T_2_from_1 is None else _planar(gt.T_2_from_1)
            inter = (lvl.mask & static).sum()
            iou = float(inter / max((lvl.mask | static).sum(), 1))
        else:
            inter_k = np.bincount(inst[lvl.mask] + 1, minlength=n_ids)
            inter_k[:2] = 0  # invalid cells and the static world are no agent
            iou_k = inter_k / np.maximum(area + lvl.n_cells - inter_k, 1)
            best = int(np.argmax(iou_k))
            if inter_k[best] == 0:
                scores.append(LevelScore(lvl.index, None, 0.0, None, None, None, None, static_frac))
                continue
            k, iou = best - 1, float(iou_k[best])
            target = inst == k
            moving = bool(2 * moving_area[best] > area[best])
            gt_motion = motions.get(k)
        errs = (None, None, None)
        if gt_motion is not None and target.any():
            errs = _errors(lvl.R, lvl.t_m, *gt_motion, _centroid_m(target, spec))
        scores.append(LevelScore(lvl.index, k, iou, moving, *errs, static_frac))
    return scores


def score_pair(
    extraction: Extraction, frame_1: Frame, frame_2: Frame, spec: GridSpec
) -> list[LevelScore]:
    """:func:`score_levels` against the ground truth of the pair (frame_1 -> frame_2)."""
    gt = rasterise_gt(frame_1, frame_2, spec)
    ids = np.unique(gt.instance_id[gt.instance_id > 0])
    return score_levels(extraction, gt, spec, gt_instance_motions(frame_1, ids))
