"""Rotated bird's-eye-view IoU of boxes (the paper's tracking IoU, Section V-B).

A box footprint is the rectangle of length l along its heading ``yaw`` and width w across
it, centred at (x, y) in the lidar frame. Intersections are computed exactly on the
polygons with shapely (vectorised over pairs; imported lazily, it is only needed here).
"""

from __future__ import annotations

import numpy as np

from flowcore.errors import DegenerateInputError
from flowcore.frame import Boxes


def box_corners_bev(
    centre_xy: np.ndarray, length_m: np.ndarray, width_m: np.ndarray, yaw_rad: np.ndarray
) -> np.ndarray:
    """(K, 2) centres, (K,) lengths, widths, yaws -> (K, 4, 2) footprint corners, metres.

    Corner order: (+l/2, +w/2), (-l/2, +w/2), (-l/2, -w/2), (+l/2, -w/2) in the box frame,
    which is counter-clockwise for positive l and w.
    """
    c = np.asarray(centre_xy, dtype=np.float64).reshape(-1, 2)
    lw = np.stack(
        np.broadcast_arrays(np.asarray(length_m, float), np.asarray(width_m, float)), -1
    ).reshape(-1, 2)
    yaw = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)
    if not (len(c) == len(lw) == len(yaw)):
        raise ValueError(
            f"expected K centres, sizes and yaws, got {c.shape}, {lw.shape}, {yaw.shape}"
        )
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
    local = 0.5 * signs[None] * lw[:, None, :]  # (K, 4, 2)
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = cos * local[..., 0] - sin * local[..., 1] + c[:, :1]
    y = sin * local[..., 0] + cos * local[..., 1] + c[:, 1:]
    return np.stack([x, y], axis=-1)


def bev_iou_pairs(corners_a: np.ndarray, corners_b: np.ndarray) -> np.ndarray:
    """IoU of box a[k] with box b[k]: (K, 4, 2), (K, 4, 2) corners -> (K,) in [0, 1].

    Raises DegenerateInputError for a box of zero area (its IoU has no meaning).
    """
    import shapely

    a = np.asarray(corners_a, dtype=np.float64)
    b = np.asarray(corners_b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 3 or a.shape[1:] != (4, 2):
        raise ValueError(f"expected two (K,4,2) corner arrays, got {a.shape} and {b.shape}")
    if len(a) == 0:
        return np.zeros(0)
    pa, pb = shapely.polygons(a), shapely.polygons(b)
    area_a, area_b = shapely.area(pa), shapely.area(pb)
    if (area_a <= 0).any() or (area_b <= 0).any():
        raise DegenerateInputError("a box has zero footprint area (length or width 0)")
    inter = shapely.area(shapely.intersection(pa, pb))
    return inter / (area_a + area_b - inter)


def bev_iou(boxes_a: Boxes, boxes_b: Boxes) -> np.ndarray:
    """Pairwise-by-position BEV IoU of two equally long :class:`Boxes`: (K,) values."""
    if len(boxes_a) != len(boxes_b):
        raise ValueError(f"expected equally many boxes, got {len(boxes_a)} and {len(boxes_b)}")
    return bev_iou_pairs(_corners(boxes_a), _corners(boxes_b))


def _corners(boxes: Boxes) -> np.ndarray:
    return box_corners_bev(
        boxes.centre_lidar[:, :2], boxes.size_lwh[:, 0], boxes.size_lwh[:, 1], boxes.yaw_rad
    )
