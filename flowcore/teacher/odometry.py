"""The teacher's ego motion: KISS-ICP (its default configuration) over a sequence's scans,
computed once and cached on disk with a version key.

Poses are T_world_from_lidar with the world at the first registered scan (KISS-ICP's own
frame); only relative motions ``T_2_from_1 = inv(P_2) @ P_1`` are used.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from flowcore.fileio import atomic_write_bytes, stdout_to_stderr
from flowcore.frame import Sequence
from flowcore.paths import cache_dir

ODOMETRY_VERSION = 1


def _key(seq: Sequence, frames: range) -> str:
    import kiss_icp

    first = seq.frame(frames.start).points_lidar
    h = hashlib.sha256()
    h.update(
        f"{ODOMETRY_VERSION}|{kiss_icp.__version__}|{seq.name}|{frames.start}|{frames.stop}".encode()
    )
    h.update(np.ascontiguousarray(first[:2000]).tobytes())
    h.update(str(first.shape).encode())
    return h.hexdigest()[:16]


def _cache_path(seq: Sequence, frames: range) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in seq.name)[:64]
    return (
        cache_dir()
        / "teacher"
        / f"kiss_{safe}_{frames.start}_{frames.stop}_{_key(seq, frames)}.npy"
    )


class Registration:
    """KISS-ICP (its default configuration) registering scans one at a time, in order:
    for a caller that spreads a sequence over many steps (the app's trajectory job).
    Raises ImportError without kiss-icp."""

    def __init__(self) -> None:
        from kiss_icp.config import load_config
        from kiss_icp.kiss_icp import KissICP

        self._odom = KissICP(load_config(None))
        self._no_timestamps = np.zeros(0)  # per-point zeros would make deskewing divide by 0
        self.count = 0

    def add(self, points: np.ndarray) -> tuple[np.ndarray, float]:
        """Register the next (N, >=3) scan: its (4, 4) float64 pose T_world_from_lidar
        (world = the first scan) and the registration time in ms."""
        xyz = np.asarray(points)[:, :3].astype(np.float64)
        with stdout_to_stderr():  # its C++ core prints on fd 1, which may hold a JSON object
            t0 = time.perf_counter()
            self._odom.register_frame(xyz, self._no_timestamps)
            ms = 1000.0 * (time.perf_counter() - t0)
        self.count += 1
        return self._odom.last_pose.copy(), ms


def register(
    scans: Iterable[np.ndarray], *, on_scan: Callable[[], object] | None = None
) -> tuple[np.ndarray, list[float]]:
    """KISS-ICP (its default configuration) over (N, >=3) scans in order: (len, 4, 4)
    float64 poses T_world_from_lidar (world = the first scan) and each scan's registration
    time in ms. ``on_scan`` is called after each (a progress bar). Raises ImportError
    without kiss-icp; non-finite poses are the caller's to judge."""
    registration = Registration()
    poses, ms = [], []
    for pts in scans:
        pose, t_ms = registration.add(pts)
        poses.append(pose)
        ms.append(t_ms)
        if on_scan is not None:
            on_scan()
    return np.stack(poses), ms


def kiss_icp_poses(seq: Sequence, frames: range, *, use_cache: bool = True) -> np.ndarray:
    """(len(frames), 4, 4) float64 KISS-ICP poses of ``frames`` (registered in order from
    ``frames.start``). Cached under ``$FLOWVIZ_CACHE/teacher``.

    Raises:
        ValueError: fewer than two frames, or KISS-ICP gave non-finite poses.
    """
    if len(frames) < 2 or frames.step != 1:
        raise ValueError(f"need a contiguous range of at least two frames, got {frames}")
    path = _cache_path(seq, frames) if use_cache else None
    if path is not None and path.is_file():
        poses = np.load(path)
        if poses.shape == (len(frames), 4, 4) and np.isfinite(poses).all():
            return poses
    out, _ = register(seq.frame(i).points_lidar for i in frames)
    if not np.isfinite(out).all():
        raise ValueError(f"KISS-ICP gave non-finite poses on {seq.name} frames {frames}")
    if path is not None:
        import io

        buf = io.BytesIO()
        np.save(buf, out)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, buf.getvalue())
    return out


def pair_motion(points_1: np.ndarray, points_2: np.ndarray) -> np.ndarray:
    """(4, 4) T_2_from_1 of two scans (N, >=3) registered alone by KISS-ICP (its default
    configuration, no motion prior): for a frame pair taken out of its sequence, where
    :func:`kiss_icp_poses` over the run is not at hand."""
    (P1, P2), _ = register((points_1, points_2))
    return np.linalg.inv(P2) @ P1
