"""How much a twin scan looks like a real KITTI scan, in numbers.

Per scan: the point count, the returns per beam ring (the ring is the laser whose nominal
elevation is nearest to the point's elevation, as the twin's and the real scans carry no
ring field), histograms of range and intensity, and an occupancy count on the paper's grid
(60 m x 60 m, 0.15 m cells): cells with a point, and cells with a point more than 0.3 m or
2 m above the ground (estimated per scan as the median height of the near-road points,
so that a sloped real road does not count as obstacles). :func:`compare` sets the means of
two sets of scans side by side with their relative difference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.conventions import LIDAR_HEIGHT_M
from flowcore.sim.lidar import LidarConfig, beam_elevations_deg

RANGE_EDGES_M = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0, 120.0)
INTENSITY_EDGES = tuple(np.round(np.linspace(0.0, 1.0, 11), 2))
EXTENT_M, CELL_M = 60.0, 0.15


@dataclass(frozen=True)
class ScanStats:
    """Statistics of one scan (shapes: rings (64,), histograms as fractions of the points)."""

    n_points: int
    ring_counts: np.ndarray
    range_hist: np.ndarray
    intensity_hist: np.ndarray
    range_median_m: float
    range_p90_m: float
    intensity_mean: float
    ground_z_m: float
    cells_occupied: int
    cells_above_0p3m: int
    cells_above_2m: int


def ring_of(points_lidar: np.ndarray, config: LidarConfig = LidarConfig()) -> np.ndarray:
    """(N,) ring index 0 (top) .. 63 of each point: the laser with the nearest elevation."""
    el = np.degrees(
        np.arctan2(points_lidar[:, 2], np.hypot(points_lidar[:, 0], points_lidar[:, 1]))
    )
    nominal = beam_elevations_deg(config)  # decreasing
    idx = np.clip(np.searchsorted(-nominal, -el), 1, len(nominal) - 1)
    below_is_nearer = np.abs(nominal[idx] - el) < np.abs(nominal[idx - 1] - el)
    return np.where(below_is_nearer, idx, idx - 1)


def scan_stats(points_lidar: np.ndarray, config: LidarConfig = LidarConfig()) -> ScanStats:
    """Statistics of one (N, 4) scan in the lidar frame."""
    p = np.asarray(points_lidar, dtype=np.float64)
    r = np.linalg.norm(p[:, :3], axis=1)
    rxy = np.hypot(p[:, 0], p[:, 1])
    near_road = (rxy > 4.0) & (rxy < 12.0) & (np.abs(p[:, 2] + LIDAR_HEIGHT_M) < 0.4)
    ground = float(np.median(p[near_road, 2])) if near_road.any() else -LIDAR_HEIGHT_M
    half = EXTENT_M / 2
    inside = (np.abs(p[:, 0]) < half) & (np.abs(p[:, 1]) < half)
    n = int(round(EXTENT_M / CELL_M))
    cell = np.floor((half - p[inside, 0]) / CELL_M).astype(np.int64) * n + np.floor(
        (half - p[inside, 1]) / CELL_M
    ).astype(np.int64)
    height = p[inside, 2] - ground

    def cells(mask: np.ndarray) -> int:
        return int(len(np.unique(cell[mask])))

    rings = np.bincount(ring_of(p, config), minlength=2 * config.beams_per_block)
    return ScanStats(
        n_points=len(p),
        ring_counts=rings,
        range_hist=np.histogram(r, bins=RANGE_EDGES_M)[0] / max(len(p), 1),
        intensity_hist=np.histogram(np.clip(p[:, 3], 0, 1), bins=INTENSITY_EDGES)[0]
        / max(len(p), 1),
        range_median_m=float(np.median(r)),
        range_p90_m=float(np.percentile(r, 90)),
        intensity_mean=float(p[:, 3].mean()),
        ground_z_m=ground,
        cells_occupied=cells(np.ones(len(height), dtype=bool)),
        cells_above_0p3m=cells(height > 0.3),
        cells_above_2m=cells(height > 2.0),
    )


def figures(stats: list[ScanStats]) -> dict[str, float]:
    """Means over scans of the scalar figures, with ring counts per block and range fractions."""
    half = len(stats[0].ring_counts) // 2
    rh = np.mean([s.range_hist for s in stats], axis=0)
    ih = np.mean([s.intensity_hist for s in stats], axis=0)
    mean = lambda f: float(np.mean([f(s) for s in stats]))  # noqa: E731
    return {
        "points_per_scan": mean(lambda s: s.n_points),
        "returns_per_ring_upper": mean(lambda s: s.ring_counts[:half].mean()),
        "returns_per_ring_lower": mean(lambda s: s.ring_counts[half:].mean()),
        "range_median_m": mean(lambda s: s.range_median_m),
        "range_p90_m": mean(lambda s: s.range_p90_m),
        "frac_range_below_10m": float(rh[:2].sum()),
        "frac_range_10_to_20m": float(rh[2:4].sum()),
        "frac_range_above_20m": float(rh[4:].sum()),
        "intensity_mean": mean(lambda s: s.intensity_mean),
        "frac_intensity_below_0.2": float(ih[:2].sum()),
        "frac_intensity_0.2_to_0.4": float(ih[2:4].sum()),
        "frac_intensity_above_0.4": float(ih[4:].sum()),
        "cells_occupied": mean(lambda s: s.cells_occupied),
        "cells_above_0.3m": mean(lambda s: s.cells_above_0p3m),
        "cells_above_2m": mean(lambda s: s.cells_above_2m),
    }


def compare(twin: list[ScanStats], real: list[ScanStats]) -> dict:
    """Each figure for both sets with ``rel_diff = (twin - real) / real``, plus histograms."""
    ft, fr = figures(twin), figures(real)
    out = {
        k: {"twin": ft[k], "real": fr[k], "rel_diff": (ft[k] - fr[k]) / fr[k] if fr[k] else None}
        for k in ft
    }
    hist = {
        "range_edges_m": list(RANGE_EDGES_M),
        "range_twin": np.mean([s.range_hist for s in twin], axis=0).tolist(),
        "range_real": np.mean([s.range_hist for s in real], axis=0).tolist(),
        "intensity_edges": list(INTENSITY_EDGES),
        "intensity_twin": np.mean([s.intensity_hist for s in twin], axis=0).tolist(),
        "intensity_real": np.mean([s.intensity_hist for s in real], axis=0).tolist(),
        "ring_twin": np.mean([s.ring_counts for s in twin], axis=0).tolist(),
        "ring_real": np.mean([s.ring_counts for s in real], axis=0).tolist(),
    }
    return {"figures": out, "histograms": hist, "n_twin": len(twin), "n_real": len(real)}
