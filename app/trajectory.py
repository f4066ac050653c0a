"""Estimated and reference trajectories for display, in the lidar frame of frame 0.

The estimate chains the pipeline's fitted ``T_2_from_1`` of consecutive pairs
(:func:`flowcore.eval.trajectory.chain_poses`) from frame 0 as far as they are known
without a gap; the reference is the sequence's own ``T_world_from_lidar``. Both are
re-expressed in frame 0's lidar frame (x forward, y left, z up) so that a top view of x, y
is the street plan whatever the source's world frame (KITTI's is camera 0: z forward).

Without reference poses (a KITTI odometry sequence 11-21, a user's drive) the estimate is
shown beside KISS-ICP's odometry on the same scans (:class:`KissTrack`), registered scan
by scan by the trajectory job as far as it computes pairs.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flowcore.conventions import invert_se3, yaw_of
from flowcore.eval.trajectory import chain_poses


@dataclass(frozen=True)
class Track:
    """Poses of frames ``frames`` as (K, 4, 4) T_lidar0_from_lidar_i, float64."""

    frames: np.ndarray
    T_lidar0_from_lidar: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        return self.T_lidar0_from_lidar[:, :3, 3]

    @property
    def yaw_rad(self) -> np.ndarray:
        return np.array([yaw_of(T) for T in self.T_lidar0_from_lidar])


def reference_track(T_world_from_lidar: np.ndarray) -> Track:
    P = np.asarray(T_world_from_lidar, dtype=np.float64)
    return Track(np.arange(len(P)), invert_se3(P[0]) @ P)


def estimated_track(motions: dict[int, np.ndarray]) -> Track:
    """Chain ``motions[i] = T_i_from_{i-1}`` for i = 1, 2, ... up to the first missing one."""
    chain: list[np.ndarray] = []
    i = 1
    while i in motions:
        chain.append(motions[i])
        i += 1
    poses = chain_poses(np.asarray(chain).reshape(-1, 4, 4), np.eye(4))
    return Track(np.arange(len(poses)), poses)


def first_missing(motions: dict[int, np.ndarray], n_frames: int) -> int | None:
    """The first pair index in [1, n_frames) without a motion, or None when all are known."""
    for i in range(1, n_frames):
        if i not in motions:
            return i
    return None


class KissTrack:
    """KISS-ICP's poses of one sequence's frames 0, 1, ..., registered in order as far as
    asked (:meth:`extend_to`, one scan at a time; the trajectory job calls it, one thread).
    ``note`` says why it stopped for good (kiss-icp missing, non-finite poses)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._registration = None
        self._poses: list[np.ndarray] = []
        self.note: str | None = None

    @property
    def count(self) -> int:
        """How many frames (from frame 0) are registered."""
        return len(self._poses)

    @property
    def stopped(self) -> bool:
        return self.note is not None

    def extend_to(self, frame: int, points_of: Callable[[int], np.ndarray]) -> None:
        """Register frames up to ``frame`` (``points_of(i)``: frame i's (N, >=3) scan)."""
        while self.count <= frame and not self.stopped:
            if self._registration is None:
                try:
                    from flowcore.teacher.odometry import Registration

                    self._registration = Registration()
                except ImportError:
                    self.note = "KISS-ICP is not installed (pip install kiss-icp)"
                    return
            pose, _ = self._registration.add(points_of(self.count))
            if not np.isfinite(pose).all():
                self.note = f"KISS-ICP gave a non-finite pose at frame {self.count}; stopped there"
                return
            with self._lock:
                self._poses.append(pose)

    def track(self) -> Track | None:
        """The poses so far in frame 0's lidar frame (KISS-ICP's world is frame 0), or None
        before two frames are registered."""
        with self._lock:
            poses = list(self._poses)
        return None if len(poses) < 2 else reference_track(np.stack(poses))
