"""Scene-flow error and motion-segmentation IoU against ground truth (the synthetic twin).

KITTI has no per-cell flow ground truth; the twin does. Choices (docs/metrics.md):

- End-point error (EPE) is reported in metres (primary: independent of the cell size) and
  in cells; the two differ by the factor ``cell_m`` since the cell -> metre conversion is
  an axis swap and a scaling.
- Only cells valid in the ground truth count, split into static (GT motion mask 1) and
  moving (GT motion mask 0) by the mask convention of :mod:`flowcore.conventions`.
- Outliers follow KITTI 2015's scene-flow rule "EPE > 3 px and > 5 % of |GT|", with the
  3 px replaced by 0.3 m (2 cells of 0.15 m, about the paper's per-frame motion accuracy).
- Moving-region IoU: predicted moving = predicted motion mask < 0.5, GT moving = GT mask
  < 0.5, both on GT-valid cells; None when neither has a moving cell.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

OUTLIER_ABS_M = 0.3  # KITTI 2015 uses 3 px; 0.3 m = 2 cells of 0.15 m
OUTLIER_REL = 0.05  # KITTI 2015: and 5 % of the ground-truth magnitude


def _check(flow_pred: np.ndarray, flow_gt: np.ndarray, *masks: np.ndarray) -> None:
    if flow_pred.ndim != 3 or flow_pred.shape[0] != 2 or flow_pred.shape != flow_gt.shape:
        raise ValueError(
            f"expected two (2,H,W) flows of equal shape, got {flow_pred.shape} and {flow_gt.shape}"
        )
    for m in masks:
        if m.shape != flow_pred.shape[1:]:
            raise ValueError(f"expected (H,W) masks {flow_pred.shape[1:]}, got {m.shape}")


def endpoint_error_cells(flow_pred_cells: np.ndarray, flow_gt_cells: np.ndarray) -> np.ndarray:
    """(2, H, W), (2, H, W) flows in cells -> (H, W) Euclidean end-point error in cells."""
    p, g = np.asarray(flow_pred_cells, np.float64), np.asarray(flow_gt_cells, np.float64)
    _check(p, g)
    return np.sqrt(((p - g) ** 2).sum(axis=0))


@dataclass(frozen=True)
class FlowErrors:
    """Mean EPE on GT-valid cells (None where a set is empty), outlier percentage, counts."""

    epe_static_m: float | None
    epe_moving_m: float | None
    epe_all_m: float | None
    epe_static_cells: float | None
    epe_moving_cells: float | None
    outlier_pct: float | None
    n_static: int
    n_moving: int

    def as_dict(self) -> dict:
        return asdict(self)


def _mean(x: np.ndarray) -> float | None:
    return float(x.mean()) if x.size else None


def flow_errors(
    flow_pred_cells: np.ndarray,
    flow_gt_cells: np.ndarray,
    valid_gt: np.ndarray,
    motion_mask_gt: np.ndarray,
    *,
    cell_m: float,
    outlier_abs_m: float = OUTLIER_ABS_M,
    outlier_rel: float = OUTLIER_REL,
) -> FlowErrors:
    """EPE of a (2, H, W) flow in cells against GT, on static and moving cells separately.

    Args:
        flow_pred_cells, flow_gt_cells: (2, H, W) ``flow_2_from_1`` in cells.
        valid_gt: (H, W) 1 where the GT flow is defined (e.g. occupied in frame 1).
        motion_mask_gt: (H, W) 1 = static, 0 = moving (values < 0.5 count as moving).
        cell_m: cell size, metres.
    """
    valid = np.asarray(valid_gt) > 0.5
    static = np.asarray(motion_mask_gt) >= 0.5
    epe_c = endpoint_error_cells(flow_pred_cells, flow_gt_cells)
    _check(np.asarray(flow_pred_cells), np.asarray(flow_gt_cells), valid, static)
    epe_m = epe_c * cell_m
    gt_mag_m = np.sqrt((np.asarray(flow_gt_cells, np.float64) ** 2).sum(axis=0)) * cell_m
    outlier = (epe_m > outlier_abs_m) & (epe_m > outlier_rel * gt_mag_m)
    s, mv = valid & static, valid & ~static
    out = _mean(outlier[valid])
    return FlowErrors(
        epe_static_m=_mean(epe_m[s]),
        epe_moving_m=_mean(epe_m[mv]),
        epe_all_m=_mean(epe_m[valid]),
        epe_static_cells=_mean(epe_c[s]),
        epe_moving_cells=_mean(epe_c[mv]),
        outlier_pct=None if out is None else 100.0 * out,
        n_static=int(s.sum()),
        n_moving=int(mv.sum()),
    )


def moving_iou(
    motion_mask_pred: np.ndarray,
    motion_mask_gt: np.ndarray,
    valid_gt: np.ndarray,
    *,
    threshold: float = 0.5,
) -> float | None:
    """IoU of the moving regions on GT-valid cells. All (H, W); masks 1 = static, 0 = moving.

    Returns None when neither mask has a moving valid cell (IoU undefined).
    """
    pred, gt, valid = (
        np.asarray(a, np.float64) for a in (motion_mask_pred, motion_mask_gt, valid_gt)
    )
    if not (pred.shape == gt.shape == valid.shape) or pred.ndim != 2:
        raise ValueError(f"expected three (H,W) masks, got {pred.shape}, {gt.shape}, {valid.shape}")
    v = valid > 0.5
    mp, mg = (pred < threshold) & v, (gt < threshold) & v
    union = int((mp | mg).sum())
    return None if union == 0 else float((mp & mg).sum() / union)
