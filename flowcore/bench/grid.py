"""``flowviz bench grid``: the grid map of one scan against KISS-ICP registering the same scan.

The target (issue: grid maps) is that all layers of a real ~122k-point scan, shadows
included, cost at most half of one KISS-ICP ``register_frame`` on that scan. Both are timed
in the same process on the same scan, in three adjacent phases, each warm on its own code:

1. KISS-ICP (its default configuration from ``kiss_icp.config.load_config(None)``: max
   range 100 m, voxel 1 m, all cores), fresh in every repeat, first registers the scans
   before the target, so that the timed call is a steady-state one against a local map of
   several frames;
2. ``compute_grid`` (default 60 m / 0.15 m grid, tile ground, 1200-sector shadows; one
   core): three untimed calls, then ``repeats`` timed ones back to back;
3. KISS-ICP as in 1 with ``max_num_threads = 1``: a one-core reference.

Phases rather than interleaving: right after KISS-ICP the grid measured up to 1.5x its
CPU time in wall time (KISS-ICP's worker threads keep spinning for a while, on a 2-core
machine on the grid's core) and a pause to let them idle made it worse (caches and clock
gone cold); neither is the grid's own cost.

With the shared KITTI scans (``../shared/data``) present, the target is the last of the
five real scans; without them, a synthetic HDL-64E-like scan of a street (ground, two
building fronts, parked cars) stands in, and the result says so.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from flowcore.conventions import LIDAR_HEIGHT_M
from flowcore.grid.config import GridConfig
from flowcore.grid.ground import estimate_ground_z
from flowcore.grid.layers import compute_grid
from flowcore.grid.shadow import cast_shadows
from flowcore.grid.spec import GridSpec
from flowcore.paths import shared_data_dir

TARGET_RATIO = 0.5
_GRID_WARMUP = 3
_RAW_SCANS = Path("kitti/raw_scans/velodyne_points/data")


def run(*, repeats: int = 15) -> dict:
    """Median ms of ``compute_grid`` and of KISS-ICP ``register_frame`` on the same scan.

    Returns:
        A JSON-ready dict: ``grid_ms_median``, ``kiss_icp_register_ms_median``,
        ``ratio_grid_over_kiss``, ``target_ratio``, ``target_met``, ``scan`` (path or
        ``"synthetic"``), ``n_points``, the grid's ``grid_breakdown_ms`` and the settings.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    scans, names = _load_scans()
    target = scans[-1]
    spec, config = GridSpec(), GridConfig()
    compute_grid(target, spec, config=config)  # warm the per-grid caches
    kiss = _kiss_or_none()
    kiss_ms: list[float] = []
    kiss_1t_ms: list[float] = []
    if kiss is not None:
        for i in range(repeats):
            kiss_ms.append(_time_kiss(kiss["KissICP"], kiss["config"], scans))
            print(f"bench grid: KISS-ICP {i + 1}/{repeats}", file=sys.stderr)
    grid_ms: list[float] = []
    for i in range(_GRID_WARMUP + repeats):
        t0 = time.perf_counter()
        compute_grid(target, spec, config=config)
        if i >= _GRID_WARMUP:
            grid_ms.append((time.perf_counter() - t0) * 1e3)
    print(f"bench grid: grid {repeats}/{repeats}", file=sys.stderr)
    if kiss is not None:
        for i in range(repeats):
            kiss_1t_ms.append(_time_kiss(kiss["KissICP"], kiss["config_1_thread"], scans))
            print(f"bench grid: KISS-ICP 1 thread {i + 1}/{repeats}", file=sys.stderr)

    grid_med = float(np.median(grid_ms))
    kiss_med = float(np.median(kiss_ms)) if kiss_ms else None
    ratio = grid_med / kiss_med if kiss_med else None
    kiss_1t_med = float(np.median(kiss_1t_ms)) if kiss_1t_ms else None
    return {
        "grid_ms_median": round(grid_med, 3),
        "kiss_icp_register_ms_median": None if kiss_med is None else round(kiss_med, 3),
        "ratio_grid_over_kiss": None if ratio is None else round(ratio, 4),
        "target_ratio": TARGET_RATIO,
        "target_met": None if ratio is None else bool(ratio <= TARGET_RATIO),
        "scan": names[-1],
        "n_points": int(len(target)),
        "repeats": repeats,
        # the grid runs on one core; KISS-ICP's default uses all of them: also on one core
        "kiss_icp_1_thread_register_ms_median": None
        if kiss_1t_med is None
        else round(kiss_1t_med, 3),
        "ratio_grid_over_kiss_1_thread": None
        if kiss_1t_med is None
        else round(grid_med / kiss_1t_med, 4),
        "grid_ms_all": [round(t, 3) for t in grid_ms],
        "kiss_icp_register_ms_all": [round(t, 3) for t in kiss_ms],
        "grid_breakdown_ms": _breakdown(target, spec, config, repeats),
        "grid": {"extent_m": spec.extent_m, "cell_m": spec.cell_m, "shape": list(spec.shape)},
        "kiss_icp": None if kiss is None else kiss["info"],
        "registered_before_target": [str(n) for n in names[:-1]],
        "cpu_count": os.cpu_count(),
    }


def _time_kiss(kiss_icp_class, config, scans: list[np.ndarray]) -> float:
    """ms of the last scan's ``register_frame`` after the earlier ones built the map."""
    odometry = kiss_icp_class(config=config)
    no_timestamps = np.zeros(0)
    for scan in scans[:-1]:
        odometry.register_frame(scan[:, :3].astype(np.float64), no_timestamps)
    frame = scans[-1][:, :3].astype(np.float64)  # conversion not timed: KISS-ICP's input type
    t0 = time.perf_counter()
    odometry.register_frame(frame, no_timestamps)
    return (time.perf_counter() - t0) * 1e3


def _kiss_or_none() -> dict | None:
    try:
        import kiss_icp
        from kiss_icp.config import load_config
        from kiss_icp.kiss_icp import KissICP
    except ImportError:
        print(
            "bench grid: kiss-icp is not installed (pip install kiss-icp); no reference",
            file=sys.stderr,
        )
        return None
    config = load_config(None)  # KISS-ICP's defaults; voxel size from max range
    config_1_thread = config.model_copy(deep=True)
    config_1_thread.registration.max_num_threads = 1
    info = {
        "version": getattr(kiss_icp, "__version__", None),
        "config": "kiss_icp.config.load_config(None)",
        "max_range_m": config.data.max_range,
        "voxel_size_m": config.mapping.voxel_size,
        "deskew": config.data.deskew,
        "max_num_threads": config.registration.max_num_threads,
    }
    return {"KissICP": KissICP, "config": config, "config_1_thread": config_1_thread, "info": info}


def _breakdown(points: np.ndarray, spec: GridSpec, config: GridConfig, repeats: int) -> dict:
    """Median ms of the ground and shadow steps alone; the rest is per-cell accumulation."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    grid = compute_grid(points, spec, config=config)
    min_z = np.where(
        grid.layer("count") > 0, grid.layer("min_height") + grid.ground_z_lidar, np.inf
    )
    min_z = min_z.astype(np.float32)
    ground_ms, shadow_ms, total_ms = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        estimate_ground_z(min_z, spec, config=config.ground)
        t1 = time.perf_counter()
        cast_shadows(x, y, z, grid.ground_z_lidar, spec, config=config.shadow)
        t2 = time.perf_counter()
        compute_grid(points, spec, config=config)
        t3 = time.perf_counter()
        ground_ms.append((t1 - t0) * 1e3)
        shadow_ms.append((t2 - t1) * 1e3)
        total_ms.append((t3 - t2) * 1e3)
    ground, shadow, total = (float(np.median(v)) for v in (ground_ms, shadow_ms, total_ms))
    return {
        "ground": round(ground, 3),
        "shadow": round(shadow, 3),
        "cells_and_assembly": round(max(total - ground - shadow, 0.0), 3),
    }


def _load_scans() -> tuple[list[np.ndarray], list[str]]:
    """The real shared scans in order, else five synthetic ones; with their names."""
    root = shared_data_dir()
    paths = sorted((root / _RAW_SCANS).glob("*.bin")) if root is not None else []
    if len(paths) >= 2:
        from flowcore.kitti.velodyne import read_velodyne_bin

        return [read_velodyne_bin(p) for p in paths], [str(p) for p in paths]
    print("bench grid: shared KITTI scans absent; using a synthetic street scan", file=sys.stderr)
    return synthetic_street_scans(5), ["synthetic"] * 5


def synthetic_street_scans(n_frames: int, *, speed_m_per_frame: float = 1.0) -> list[np.ndarray]:
    """HDL-64E-like scans of a straight street, the sensor driving along +x.

    64 lasers from -24.8 to +2 deg elevation, 2000 azimuth steps (~128k rays), 100 m range.
    The scene (world frame = lidar frame of frame 0): ground z = -1.73 m, building fronts
    at y = +-9 m, 12 m high, and six parked cars (4.2 x 1.8 x 1.5 m boxes).

    Returns:
        ``n_frames`` (N_i, 4) float32 scans x, y, z, intensity in their own lidar frames.
    """
    elevation = np.deg2rad(np.linspace(-24.8, 2.0, 64))
    azimuth = np.linspace(-np.pi, np.pi, 2000, endpoint=False)
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    cars = np.array(
        [[8.0, 5.5], [16.0, -5.5], [24.0, 5.5], [-10.0, -5.5], [35.0, -5.5], [-22.0, 5.5]]
    )
    scans = []
    for i in range(n_frames):
        origin = np.array([i * speed_m_per_frame, 0.0, 0.0])
        t, intensity = _street_hits(origin, d, cars)
        hit = np.isfinite(t)
        points = d[hit] * t[hit, None]  # lidar frame = world frame shifted by the origin
        scans.append(np.concatenate([points, intensity[hit, None]], 1).astype(np.float32))
    return scans


def _street_hits(
    origin: np.ndarray, d: np.ndarray, cars: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(R,) ray length to the first surface (inf for none within 100 m) and its intensity."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < 0, (-LIDAR_HEIGHT_M - origin[2]) / d[:, 2], np.inf)
        t_wall = np.where(d[:, 1] != 0, (np.sign(d[:, 1]) * 9.0 - origin[1]) / d[:, 1], np.inf)
        wall_z = origin[2] + t_wall * d[:, 2]
        t_wall = np.where((t_wall > 0) & (wall_z < 12.0 - LIDAR_HEIGHT_M), t_wall, np.inf)
        t_car = np.full(len(d), np.inf)
        for cx, cy in cars:
            lo = np.array([cx - 2.1, cy - 0.9, -LIDAR_HEIGHT_M]) - origin
            hi = np.array([cx + 2.1, cy + 0.9, -LIDAR_HEIGHT_M + 1.5]) - origin
            t1, t2 = lo / d, hi / d
            near = np.max(np.minimum(t1, t2), axis=1)
            far = np.min(np.maximum(t1, t2), axis=1)
            t_car = np.minimum(t_car, np.where((far >= near) & (near > 0), near, np.inf))
    t = np.stack([t_ground, t_wall, t_car], 1)
    which = np.argmin(t, 1)
    t_min = t[np.arange(len(d)), which]
    t_min[t_min > 100.0] = np.inf
    return t_min, np.array([0.25, 0.45, 0.8])[which]
