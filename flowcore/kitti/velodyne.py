"""Velodyne scans: KITTI ``.bin`` files of float32 x, y, z, reflectance (lidar frame, m)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError
from flowcore.kitti._textio import atomic_write_bytes, require_file, unreadable

_POINT_BYTES = 16  # 4 little-endian float32 per point
# A Velodyne HDL-64E scan has ~120,000 points. 10 million load and grid in ~1.5 s and
# ~0.6 GB; beyond this many (256 MiB of file) a scan is refused before anything is read,
# so that a wrong or hostile file cannot exhaust memory.
MAX_SCAN_POINTS = 16 * 1024 * 1024


def read_velodyne_bin(path: str | Path) -> np.ndarray:
    """Read a scan.

    Returns:
        (N, 4) float32 x, y, z (lidar frame, m) and reflectance; (0, 4) for an empty file
        (an empty scan is valid: its grid map is all zeros).

    Raises:
        DataFormatError: the file is missing or not a regular file, its size is not a
            multiple of 16 bytes (a truncated or foreign file), it holds more than
            :data:`MAX_SCAN_POINTS` points, or a point is NaN or infinite (the message
            names the first such point).
        UnreadableFileError: the file exists but cannot be read (permissions).
    """
    p = require_file(path)
    size = p.stat().st_size
    if size % _POINT_BYTES:
        raise DataFormatError(
            p, f"size {size} bytes is not a multiple of {_POINT_BYTES} (4 float32 per point)"
        )
    n = size // _POINT_BYTES
    if n > MAX_SCAN_POINTS:
        raise DataFormatError(
            p,
            f"holds {n:,} points, more than the limit of {MAX_SCAN_POINTS:,} a scan may have "
            "(a Velodyne HDL-64E scan has ~120,000); refusing to load it",
        )
    try:
        points = np.fromfile(p, dtype="<f4")
    except OSError as exc:  # permissions, an I/O error
        raise unreadable(p, exc) from None
    if points.size != 4 * n:  # the file changed between stat and read
        raise DataFormatError(p, f"changed while being read ({size} bytes expected)")
    points = points.reshape(-1, 4)
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataFormatError(p, f"point {i} is not finite: {points[i].tolist()}")
    return points.astype(np.float32, copy=False)


def write_velodyne_bin(path: str | Path, points_lidar: np.ndarray) -> Path:
    """Write (N, 4) x, y, z, reflectance as a KITTI ``.bin`` scan (atomically).

    Raises:
        ValueError: wrong shape, or non-finite values (the reader would reject the file).
    """
    pts = np.asarray(points_lidar)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"points_lidar must be (N, 4), got {pts.shape}")
    pts = pts.astype("<f4", copy=False)
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"point {i} is not finite: {pts[i].tolist()}")
    return atomic_write_bytes(path, np.ascontiguousarray(pts).tobytes())
