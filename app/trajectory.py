"""Estimated and reference trajectories for display, in the lidar frame of frame 0.

The estimate chains the pipeline's fitted ``T_2_from_1`` of consecutive pairs
(:func:`flowcore.eval.trajectory.chain_poses`) from frame 0 as far as they are known
without a gap; the reference is the sequence's own ``T_world_from_lidar``. Both are
re-expressed in frame 0's lidar frame (x forward, y left, z up) so that a top view of x, y
is the street plan whatever the source's world frame (KITTI's is camera 0: z forward).
"""

from __future__ import annotations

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
