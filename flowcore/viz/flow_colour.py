"""Flow (2, H, W) in cells -> RGB: hue = direction, value = magnitude, saturation 1.

The magnitude scale is one constant for all frames and views (DESIGN.md "Conventions"):
:data:`FLOW_FULL_SCALE_CELLS` cells map to full value, longer vectors saturate. 16 cells is
2.4 m per frame at 0.15 m cells, about the KITTI maximum of 2.5 m translation per frame
(PAPER.md, Section V), so ego motion never saturates while a car's own 0.5 m per frame
(compensated flow) still reads at value ~0.2.

Direction is measured in the image as drawn (columns right, rows down): hue 0 (red) is a
displacement to the right (+columns, i.e. towards -y in the lidar frame), hue 90 deg
(chartreuse) downwards (+rows, backwards along -x), and so on, counter-clockwise on screen
being decreasing hue. The legend (:func:`flowcore.viz.legend.flow_legend`) is drawn with
this same function, so the two cannot disagree.
"""

from __future__ import annotations

import cv2
import numpy as np

FLOW_FULL_SCALE_CELLS = 16.0


def flow_to_rgb(
    flow_cells: np.ndarray, *, full_scale_cells: float = FLOW_FULL_SCALE_CELLS
) -> np.ndarray:
    """Colour a flow field.

    Args:
        flow_cells: (2, H, W) flow in cells, channel 0 along columns, 1 along rows.
        full_scale_cells: magnitude shown at full value (keep the default to compare views).

    Returns:
        (H, W, 3) uint8 RGB. Non-finite vectors are black.
    """
    flow = np.asarray(flow_cells)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ValueError(f"flow must be (2, H, W), got {flow.shape}")
    if not full_scale_cells > 0:
        raise ValueError(f"full_scale_cells must be positive, got {full_scale_cells}")
    if flow.shape[1] * flow.shape[2] == 0:
        return np.zeros((*flow.shape[1:], 3), np.uint8)
    d = flow.astype(np.float32, copy=True)
    finite = np.isfinite(d).all(axis=0)
    d[:, ~finite] = 0.0
    # cv2.cartToPolar: atan2(rows, cols) in degrees [0, 360) (about 0.3 deg accurate) and the
    # magnitude in one pass, several times faster than numpy's arctan2 + hypot.
    magnitude, hue_deg = cv2.cartToPolar(d[0], d[1], angleInDegrees=True)
    value = np.minimum(magnitude * np.float32(1.0 / full_scale_cells), np.float32(1.0))
    return hsv_to_rgb(hue_deg, value)


def hsv_to_rgb(hue_deg: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Saturation-1 HSV -> (..., 3) uint8 RGB; ``hue_deg`` in [0, 360), ``value`` in [0, 1].

    cv2's float conversion (H in degrees, S and V in [0, 1]) is the standard hexcone model
    and ~15x faster than numpy sector selection on a 400 x 400 map.
    """
    h = np.asarray(hue_deg, dtype=np.float32)
    v = np.asarray(value, dtype=np.float32)
    if h.shape != v.shape:
        raise ValueError(f"hue and value shapes differ: {h.shape} vs {v.shape}")
    if v.size == 0:
        return np.zeros((*v.shape, 3), np.uint8)
    flat_h = np.ascontiguousarray(h.reshape(1, -1))
    if flat_h.min() < 0.0 or flat_h.max() >= 360.0:  # float modulo is slow: only when needed
        flat_h = flat_h % np.float32(360.0)
    flat_v = np.ascontiguousarray(np.clip(v.reshape(1, -1), 0.0, 1.0))
    hsv = cv2.merge([flat_h, np.ones_like(flat_v), flat_v])
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return cv2.convertScaleAbs(rgb, alpha=255.0).reshape(*v.shape, 3)  # rounds and saturates
