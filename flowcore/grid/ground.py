"""Ground height per cell, against which the height layers are measured (paper Section V).

The paper measures heights "above ground" without saying how the ground is found. A flat
plane at the mounting height is wrong on slopes and when the car pitches (a 2 % grade is
0.6 m at 30 m), so the default is a robust per-tile estimate:

1. per tile (3 m x 3 m), the 10th percentile of the occupied cells' *minimum* z; cell
   minima rather than points, so a dense wall or car does not outvote the road around it;
2. a tile is rejected when it has few occupied cells, lies outside the cone
   ``|z + h| <= slack + max_slope * r`` around the sensor's footprint, or stands higher
   than its lowest neighbour by more than the slope allows (a tile of only car roofs or
   canopy);
3. rejected tiles are filled from the mean of their accepted neighbours (two passes), the
   rest from the flat prior z = -h;
4. the tile grid is bilinearly interpolated to cells (tile centres carry the estimates).
"""

from __future__ import annotations

import cv2
import numpy as np

from flowcore.grid.config import GroundConfig
from flowcore.grid.spec import GridSpec


def estimate_ground_z(
    min_z_lidar: np.ndarray,
    occupied: np.ndarray,
    spec: GridSpec,
    *,
    config: GroundConfig = GroundConfig(),
) -> np.ndarray:
    """Ground height of every cell.

    Args:
        min_z_lidar: (H, W) lowest point z per cell in the lidar frame, m (ignored where
            not ``occupied``).
        occupied: (H, W) bool, cells holding at least one point.
        spec: the grid.
        config: method and tolerances.

    Returns:
        (H, W) float32 ground z in the lidar frame, m (about -1.73 on flat road).
    """
    if min_z_lidar.shape != spec.shape or occupied.shape != spec.shape:
        raise ValueError(
            f"expected {spec.shape} min_z_lidar and occupied, got {min_z_lidar.shape} and {occupied.shape}"
        )
    prior = np.float32(-config.sensor_height_m)
    if config.method == "flat":
        return np.full(spec.shape, prior, dtype=np.float32)
    tiles, valid, tc = _tile_percentile(min_z_lidar, occupied, config)
    n_t = tiles.shape[0]
    r_tile = _tile_centre_range_m(spec, tc, n_t)
    bound = config.slack_m + config.max_slope * r_tile
    valid &= np.abs(tiles - prior) <= bound
    # a tile higher than its lowest accepted neighbour by more than the slope allows
    # between tile centres holds no ground (roofs of cars, canopy, a wall's top)
    step = config.slack_m + config.max_slope * config.tile_m * np.sqrt(2.0)
    lowest_nbr = cv2.erode(np.where(valid, tiles, np.inf).astype(np.float32), np.ones((3, 3), np.uint8))
    valid &= tiles <= lowest_nbr + step
    filled = _fill_from_neighbours(tiles, valid, prior)
    # cv2's bilinear resize maps destination pixel centres onto source pixel centres, so
    # each tile's estimate sits at its tile's centre cell; borders are replicated.
    ground = cv2.resize(filled, (n_t * tc, n_t * tc), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(ground[: spec.size, : spec.size])


def _tile_percentile(
    min_z_lidar: np.ndarray, occupied: np.ndarray, config: GroundConfig
) -> tuple[np.ndarray, np.ndarray, int]:
    """(T, T) per-tile percentile of cell minima, (T, T) bool with enough cells, tile cells."""
    size = min_z_lidar.shape[0]
    cell_m_guess = None  # the tile size in cells comes from the caller's spec via tile_m
    del cell_m_guess
    tc = max(1, int(round(config.tile_m / _cell_m_of(size, config))))
    n_t = -(-size // tc)
    padded = np.full((n_t * tc, n_t * tc), np.inf, dtype=np.float32)
    padded[:size, :size] = np.where(occupied, min_z_lidar, np.inf)
    per_tile = padded.reshape(n_t, tc, n_t, tc).transpose(0, 2, 1, 3).reshape(n_t * n_t, tc * tc)
    n_occ = np.isfinite(per_tile).sum(axis=1)
    # sorting puts the +inf (empty) cells last, so the k-th smallest of the first n_occ
    # values is the percentile of the occupied cells alone
    per_tile = np.sort(per_tile, axis=1)
    k = np.floor(config.percentile / 100.0 * np.maximum(n_occ - 1, 0)).astype(np.int64)
    values = per_tile[np.arange(n_t * n_t), k].reshape(n_t, n_t)
    valid = (n_occ >= config.min_cells).reshape(n_t, n_t)
    return np.where(valid, values, 0.0).astype(np.float32), valid, tc
