"""Pair augmentation (paper Section V-B): a random rotation in [-10, 10] deg and translation
in [-3.5, 3.5] m, the same for both grids of a pair.

Both parts are exact: the rotation turns the points of both scans about the sensor before
gridding (so the shadow layer's rays still start at the sensor), the translation shifts both
finished grids by a whole number of cells (zero fill: nothing was observed there). A pair
with relative motion T then shows ``A T A^-1`` — the direction of travel turns, which is
what balances KITTI's mostly forward motion. The optional relative rotation and shift (not
in the paper) turn the second scan alone by D about the sensor and move its grid by whole
cells S, so the pair shows S D A T A^-1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.train.config import AugmentConfig


@dataclass(frozen=True)
class PairAugmentation:
    """Rotation about the sensor (rad, counter-clockwise about z) and grid shift in cells,
    both applied to both scans; ``relative_yaw_rad`` turns the second scan only and
    ``relative_shift_*`` move the second grid only (they add to the pair's motion)."""

    yaw_rad: float = 0.0
    shift_rows: int = 0
    shift_cols: int = 0
    relative_yaw_rad: float = 0.0
    relative_shift_rows: int = 0
    relative_shift_cols: int = 0


def sample_augmentation(
    rng: np.random.Generator, config: AugmentConfig, *, cell_m: float
) -> PairAugmentation:
    """Draw one augmentation from the configured ranges (identity when disabled)."""
    if not config.enabled:
        return PairAugmentation()
    yaw = float(np.deg2rad(rng.uniform(-config.rotation_deg, config.rotation_deg)))
    tx, ty = rng.uniform(-config.translation_m, config.translation_m, size=2)
    rel = 0.0
    if config.relative_rotation_deg > 0:  # drawn last: older configs sample as before
        rel = float(
            np.deg2rad(rng.uniform(-config.relative_rotation_deg, config.relative_rotation_deg))
        )
    rel_r = rel_c = 0
    if config.relative_shift_cells > 0:
        n = config.relative_shift_cells
        rel_r, rel_c = (int(v) for v in rng.integers(-n, n + 1, size=2))
    # rows run along -x, columns along -y (flowcore.conventions)
    return PairAugmentation(
        yaw, int(round(-tx / cell_m)), int(round(-ty / cell_m)), rel, rel_r, rel_c
    )


def rotate_points(points_lidar: np.ndarray, yaw_rad: float) -> np.ndarray:
    """(N, 4) points turned by ``yaw_rad`` about the sensor's z axis (z, intensity kept)."""
    if yaw_rad == 0.0:
        return points_lidar
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    out = points_lidar.copy()
    x, y = points_lidar[:, 0], points_lidar[:, 1]
    out[:, 0] = c * x - s * y
    out[:, 1] = s * x + c * y
    return out


def shift_grid(layers: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(C, H, W) layers moved by (rows, cols) cells, zero-filled; content at (r, c) goes to
    (r + rows, c + cols)."""
    if rows == 0 and cols == 0:
        return layers
    out = np.zeros_like(layers)
    h, w = layers.shape[-2:]
    src_r = slice(max(0, -rows), min(h, h - rows))
    dst_r = slice(max(0, rows), min(h, h + rows))
    src_c = slice(max(0, -cols), min(w, w - cols))
    dst_c = slice(max(0, cols), min(w, w + cols))
    out[..., dst_r, dst_c] = layers[..., src_r, src_c]
    return out
