"""The shadow layer: how low the laser has seen free space over each cell (paper Section V).

Every reflection p is the end of a ray from the sensor origin (lidar frame, z = 0 at the
sensor). At horizontal range r <= r_p the ray is at height ``z(r) = s r`` with slope
``s = z_p / r_p``. Over a cell at range r the lowest ray of an azimuth sector is therefore
``r * min{s_j : rays j of the sector with r_j >= r}``: a suffix minimum of per-range-bin
slope minima. That turns ray casting into two O(N) scatters and one cumulative minimum over
an (azimuth, range) table, instead of walking every ray through the grid. A cell takes the
minimum over every sector its square covers (many near the sensor), from a sparse table of
minima over runs of sectors.

The shadow height of a cell is that lowest ray height above the cell's ground, clipped at
0 (a ray cannot reveal more than "free down to the ground"). No ray over a cell (behind a
wall, beyond the last return, ahead of a ray that returned nothing) means unobserved.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from flowcore.grid.config import ShadowConfig
from flowcore.grid.spec import GridSpec


def cast_shadows(
    x_lidar: np.ndarray,
    y_lidar: np.ndarray,
    z_lidar: np.ndarray,
    ground_z_lidar: np.ndarray,
    spec: GridSpec,
    *,
    config: ShadowConfig = ShadowConfig(),
    out: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Lowest laser height above ground over every cell.

    Args:
        x_lidar, y_lidar, z_lidar: (N,) finite reflection coordinates in the lidar frame, m.
            Points outside the grid count too: their rays cross it.
        ground_z_lidar: (H, W) ground z of every cell, lidar frame, m.
        spec: the grid.
        config: sweep resolution.
        out: optional (H, W) float32 array to write the shadow heights into.

    Returns:
        shadow_height_m: (H, W) float32, m above ground, >= 0; 0 where unobserved
            (``out`` when given).
        observed: (H, W) bool, True where at least one ray passes over or ends in the cell.
    """
    if not (x_lidar.shape == y_lidar.shape == z_lidar.shape) or x_lidar.ndim != 1:
        raise ValueError(
            f"expected (N,) x, y, z, got {x_lidar.shape}, {y_lidar.shape}, {z_lidar.shape}"
        )
    if ground_z_lidar.shape != spec.shape:
        raise ValueError(
            f"expected ground_z_lidar of shape {spec.shape}, got {ground_z_lidar.shape}"
        )
    if out is None:
        out = np.empty(spec.shape, dtype=np.float32)
    elif out.shape != spec.shape or out.dtype != np.float32:
        raise ValueError(f"out must be {spec.shape} float32, got {out.shape} {out.dtype}")
    sweep = _polar_sweep(spec, config.azimuth_bins, config.range_bin_m or spec.cell_m)
    n_a, n_r = config.azimuth_bins, sweep.n_range
    dump = n_r * n_a  # one extra table entry collects the rays that are ignored
    f32 = np.float32
    # Per-point work is done in place on a few float32 scratch arrays: this runs per frame
    # on ~122k points, where fresh temporaries (and their page faults) cost as much as the
    # arithmetic. Table indices stay below 2**24 and are exact in float32.
    r = np.multiply(x_lidar, x_lidar, dtype=f32)
    r += np.multiply(y_lidar, y_lidar, dtype=f32)
    np.sqrt(r, out=r)
    keep = r >= config.min_range_m
    keep &= r < np.inf  # callers pass finite points; this keeps an infinite one off the table
    # range bin; rays ending beyond the grid's corner range still cover the whole sweep
    polar = r * f32(1.0 / sweep.range_bin_m)
    np.floor(polar, out=polar)
    np.minimum(polar, f32(n_r - 1), out=polar)
    polar *= f32(n_a)
    polar += _azimuth_bin(x_lidar, y_lidar, n_a)
    np.copyto(polar, f32(dump), where=~keep)
    # slope z / r of each ray (r clamped for the ignored close points, which go to the dump)
    np.maximum(r, f32(config.min_range_m), out=r)
    slope = np.divide(z_lidar, r, out=r, dtype=f32)
    # (range bin, azimuth) table, range-major so the sweep below works on whole rows; it is
    # level 0 of the sparse table further down, so it is built in place there
    pyramid = np.empty(sweep.pyramid_size, dtype=f32)
    table = pyramid[: dump + 1]
    table.fill(np.inf)
    np.minimum.at(table, polar.astype(np.int64), slope)
    # suffix minimum along range: the lowest ray that reaches at least this far. A loop
    # over the ~290 range rows of 1200 azimuths is ~4x faster than ufunc.accumulate.
    rows = table[:dump].reshape(n_r, n_a)
    for i in range(n_r - 2, -1, -1):
        np.minimum(rows[i], rows[i + 1], out=rows[i])

    # A cell near the sensor spans several sectors (at 5 m, a 0.15 m cell is 1.7 deg, six
    # sectors): every ray crossing it counts, so each cell takes the minimum over the run of
    # sectors its square covers. Runs are answered from a sparse table of minima over 2**j
    # consecutive sectors: two lookups of 2**j sectors from either end of the run, with
    # 2**(j + 1) >= run length; level j is stored only for the ranges that need it.
    for rows_j, src, dst, half in sweep.levels:
        prev = pyramid[src : src + rows_j * n_a].reshape(rows_j, n_a)
        cur = pyramid[dst : dst + rows_j * n_a].reshape(rows_j, n_a)
        np.minimum(prev[:, : n_a - half], prev[:, half:], out=cur[:, : n_a - half])
        np.minimum(prev[:, n_a - half :], prev[:, :half], out=cur[:, n_a - half :])

    height = out
    # mode="clip" (the indices are in range by construction) avoids the buffered copy of
    # mode="raise"
    np.take(pyramid, sweep.cell_index[0], out=height, mode="clip")
    np.minimum(height, np.take(pyramid, sweep.cell_index[1], mode="clip"), out=height)
    height *= sweep.cell_range_m  # lowest ray z over each cell centre, +inf if none
    observed = np.isfinite(height)
    height -= ground_z_lidar
    np.maximum(height, f32(0.0), out=height)
    np.copyto(height, f32(0.0), where=~observed)
    return height, observed


class _Sweep:
    """Per-grid constants of the sweep.

    Attributes:
        range_bin_m, n_range: radial step and number of range bins.
        levels: per sparse-table level j >= 1: (rows stored, offset of level j - 1,
            offset of level j, 2**(j - 1)); level 0 is the (range, azimuth) table itself.
        pyramid_size: entries of all levels (level 0 with its dump entry).
        cell_index: (2, H, W) the two sparse-table entries whose minimum covers the sectors
            of the cell's square at the range bin of its centre.
        cell_range_m: (H, W) horizontal range of each cell centre.
    """

    def __init__(self, spec: GridSpec, azimuth_bins: int, range_bin_m: float):
        n_a = azimuth_bins
        self.range_bin_m = float(range_bin_m)
        xy = spec.cell_centres_xy().reshape(-1, 2)
        r = np.hypot(xy[:, 0], xy[:, 1])
        theta = np.arctan2(xy[:, 1], xy[:, 0])
        # the farthest cell centre needs a bin of its own; one spare for rays beyond it
        self.n_range = n_r = int(np.floor(r.max() / self.range_bin_m)) + 2
        if n_r * n_a >= 2**24:
            # cast_shadows builds table indices in float32, exact below 2**24
            raise ValueError(
                f"shadow table of {n_r} range bins x {n_a} sectors is too large; "
                "use fewer azimuth_bins or a larger range_bin_m"
            )
        k = np.minimum(np.floor(r / self.range_bin_m), n_r - 1).astype(np.int64)
        # sectors covered by the cell's square: its width across the ray direction is
        # cell (|sin| + |cos|), i.e. that angle at range r
        sector = 2.0 * np.pi / n_a
        half = 0.5 * spec.cell_m * (np.abs(np.sin(theta)) + np.abs(np.cos(theta))) / r
        u = (theta + np.pi) / sector
        lo = np.floor(u - half / sector).astype(np.int64)
        hi = np.floor(u + half / sector).astype(np.int64)
        length = np.minimum(hi - lo + 1, n_a)
        lo = np.where(length == n_a, 0, lo)
        hi = np.where(length == n_a, n_a - 1, hi)
        # the smallest j whose two windows of 2**j sectors cover the run (level 0 for runs of
        # one or two sectors: a cell narrower than a sector straddles at most two)
        level = np.maximum(np.ceil(np.log2(length)).astype(np.int64) - 1, 0)
        # level j stores rows 0 .. rows_j - 1: the nearest rows, where cells are widest
        offsets = [0]
        self.levels = []
        size = n_r * n_a + 1  # level 0 and the dump entry
        for j in range(1, int(level.max()) + 1):
            rows_j = int(k[level >= j].max()) + 1
            self.levels.append((rows_j, offsets[-1], size, 2 ** (j - 1)))
            offsets.append(size)
            size += rows_j * n_a
        self.pyramid_size = size
        base = np.asarray(offsets)[level] + k * n_a
        first = base + np.mod(lo, n_a)
        last = base + np.mod(hi - 2**level + 1, n_a)
        self.cell_index = np.stack([first, last]).reshape(2, *spec.shape)
        self.cell_range_m = r.astype(np.float32).reshape(spec.shape)
        for arr in (self.cell_index, self.cell_range_m):
            arr.setflags(write=False)


@lru_cache(maxsize=8)
def _polar_sweep(spec: GridSpec, azimuth_bins: int, range_bin_m: float) -> _Sweep:
    return _Sweep(spec, azimuth_bins, range_bin_m)


def _azimuth_bin(x: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    """(N,) float32 whole-numbered azimuth sector in [0, n); sector 0 starts at -pi (behind)."""
    a = np.arctan2(y, x, dtype=np.float32)
    a += np.float32(np.pi)
    a *= np.float32(n / (2.0 * np.pi))
    np.floor(a, out=a)
    # theta == pi (and float rounding just below it) would give n: keep it in the last sector
    np.minimum(a, np.float32(n - 1), out=a)
    return a
