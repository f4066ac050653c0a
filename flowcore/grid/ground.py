"""Ground height per cell, against which the height layers are measured (paper Section V).

The paper measures heights "above ground" without saying how the ground is found. A flat
plane at the mounting height is wrong on slopes and when the car pitches (a 2 % grade is
0.6 m at 30 m), so the default is a robust per-tile estimate held to a fitted plane:

1. per tile (3 m x 3 m), the 10th percentile of the occupied cells' *minimum* z: cell
   minima rather than points, so a dense wall or car does not outvote the road beside it,
   and a percentile rather than the minimum, so the few multipath returns far below the
   road (KITTI has some at z = -7 m) do not pull it down;
2. a plane z = a x + b y + c is fitted by least squares to the tiles within a band of the
   current plane, starting from the flat prior z = -h and narrowing the band (1.0, 0.5,
   0.3 m). Tiles holding only car roofs, walls, canopy or buildings stand above the band
   and drop out; the plane's slope is capped at ``max_slope``;
3. tiles within the last band keep their own estimate (local dips and crests up to the
   band) as a residual from the plane; the others, and empty tiles, have residual 0;
4. ground = the plane at every cell + the residuals bilinearly interpolated from the tile
   centres.

Growing the ground from tile to tile under a per-step slope limit was tried first and
drifts up building fronts one tile at a time; a global plane cannot.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from flowcore.grid.config import GroundConfig
from flowcore.grid.spec import GridSpec


def estimate_ground_z(
    min_z_lidar: np.ndarray, spec: GridSpec, *, config: GroundConfig = GroundConfig()
) -> np.ndarray:
    """Ground height of every cell.

    Args:
        min_z_lidar: (H, W) float32 lowest reflection z per cell in the lidar frame, m;
            +inf where the cell is empty.
        spec: the grid.
        config: method and tolerances.

    Returns:
        (H, W) float32 ground z in the lidar frame, m (about -1.73 on flat road).
    """
    if min_z_lidar.shape != spec.shape:
        raise ValueError(f"expected min_z_lidar of shape {spec.shape}, got {min_z_lidar.shape}")
    prior = np.float32(-config.sensor_height_m)
    if config.method == "flat":
        return np.full(spec.shape, prior, dtype=np.float32)
    tc = max(1, int(round(config.tile_m / spec.cell_m)))
    candidate, has_candidate = _tile_percentile(
        min_z_lidar.astype(np.float32, copy=False), tc, config
    )
    n_t = candidate.shape[0]
    plane, residual = _fit_plane(
        candidate, has_candidate, _tile_design(spec, tc, n_t), prior, config
    )
    # The plane is evaluated at every cell; only the tiles' residuals from it are
    # interpolated (cv2's bilinear resize maps destination pixel centres onto source pixel
    # centres, so each residual sits at its tile's centre; borders are replicated). So the
    # slope carries on to the grid's edge instead of going flat beyond the last tile centre.
    up = cv2.resize(residual, (n_t * tc, n_t * tc), interpolation=cv2.INTER_LINEAR)
    out = up if up.shape == spec.shape else np.ascontiguousarray(up[: spec.size, : spec.size])
    x_rows, y_cols = _cell_axes(spec)
    out += (plane[0] * x_rows + plane[2]).astype(np.float32)[:, None]
    out += (plane[1] * y_cols).astype(np.float32)[None, :]
    return out


def _tile_percentile(
    min_z: np.ndarray, tc: int, config: GroundConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(T, T) per-tile percentile of the finite cell minima, (T, T) bool enough cells."""
    size = min_z.shape[0]
    n_t = -(-size // tc)
    if n_t * tc != size:
        padded = np.full((n_t * tc, n_t * tc), np.inf, dtype=np.float32)
        padded[:size, :size] = min_z
        min_z = padded
    per_tile = min_z.reshape(n_t, tc, n_t, tc).transpose(0, 2, 1, 3).reshape(n_t * n_t, tc * tc)
    # sorting puts the +inf (empty) cells last, so the k-th smallest of the first n_occ
    # values is the percentile of the occupied cells alone
    per_tile = np.sort(per_tile, axis=1)
    n_occ = np.isfinite(per_tile).sum(axis=1)
    k = (config.percentile / 100.0 * np.maximum(n_occ - 1, 0)).astype(np.int64)
    values = per_tile[np.arange(n_t * n_t), k].reshape(n_t, n_t)
    has = (n_occ >= config.min_cells).reshape(n_t, n_t)
    return np.where(has, values, np.float32(0.0)), has


# ridge on (a, b) of z = a x + b y + c, in m^2: one tile's worth (3 m x 3 m) of leverage
_SLOPE_RIDGE = np.diag([9.0, 9.0, 0.0])


@lru_cache(maxsize=8)
def _tile_design(spec: GridSpec, tc: int, n_t: int) -> np.ndarray:
    """(T * T, 3) rows [x, y, 1] of every tile's centre (lidar frame, m), for the plane fit."""
    centre = np.arange(n_t) * tc + (tc - 1) / 2.0
    c, r = np.meshgrid(centre, centre)
    xy = spec.colrow_to_xy(np.stack([c, r], axis=-1)).reshape(-1, 2)
    design = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    design.setflags(write=False)
    return design


@lru_cache(maxsize=8)
def _cell_axes(spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """(H,) lidar x of every row's centres and (W,) lidar y of every column's, m."""
    idx = np.arange(spec.size, dtype=np.float64)
    x_rows = spec.colrow_to_xy(np.stack([np.zeros_like(idx), idx], 1))[:, 0]
    y_cols = spec.colrow_to_xy(np.stack([idx, np.zeros_like(idx)], 1))[:, 1]
    x_rows.setflags(write=False)
    y_cols.setflags(write=False)
    return x_rows, y_cols


def _fit_plane(
    candidate: np.ndarray,
    has: np.ndarray,
    design: np.ndarray,
    prior: np.float32,
    config: GroundConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """(3,) plane (a, b, c) of z = a x + b y + c and (T, T) float32 tile residuals from it:
    candidate - plane within the final band, 0 elsewhere."""
    plane = np.array([0.0, 0.0, float(prior)])
    z = candidate.reshape(-1).astype(np.float64)
    has_flat = has.reshape(-1)
    inlier = has_flat
    for band in config.bands_m:
        inlier = has_flat & (np.abs(z - design @ plane) <= band)
        if inlier.sum() < 3:
            break
        a = design[inlier]
        # normal equations of the 3-parameter fit (lstsq's SVD costs 10x more per frame),
        # with a weak pull of the slope towards flat: tiles all in one row (a straight
        # road seen through a gap) do not fix the slope across it
        fitted = np.linalg.solve(a.T @ a + _SLOPE_RIDGE, a.T @ z[inlier])
        slope = float(np.hypot(fitted[0], fitted[1]))
        if slope > config.max_slope:
            fitted[:2] *= config.max_slope / slope
        plane = fitted
    residual = np.where(inlier, z - design @ plane, 0.0)
    return plane, residual.reshape(candidate.shape).astype(np.float32)
