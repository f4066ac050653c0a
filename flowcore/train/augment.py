"""Pair augmentation (paper Section V-B): a random rotation in [-10, 10] deg and translation
in [-3.5, 3.5] m, applied to the points of both scans before gridding.

Gridding after the transform is exact (no resampling of sparse layers). The same SE(2)
``A`` is applied to both scans: scan k becomes ``A @ p_k``, so the pair's relative motion
becomes ``A T_2_from_1 A^-1`` — the direction of travel rotates, which is what balances the
mostly-forward motion of KITTI — and the sensor moves off the grid centre by the translation.
"""

from __future__ import annotations

import numpy as np

from flowcore.conventions import se3_from_xyz_rpy, transform_points
from flowcore.train.config import AugmentConfig


def sample_augmentation(rng: np.random.Generator, config: AugmentConfig) -> np.ndarray:
    """A (4, 4) planar rigid transform drawn from the configured ranges (identity if disabled)."""
    if not config.enabled:
        return np.eye(4)
    yaw = np.deg2rad(rng.uniform(-config.rotation_deg, config.rotation_deg))
    tx, ty = rng.uniform(-config.translation_m, config.translation_m, size=2)
    return se3_from_xyz_rpy(tx, ty, 0.0, 0.0, 0.0, yaw)


def augment_points(points_lidar: np.ndarray, A: np.ndarray) -> np.ndarray:
    """(N, 4) points -> (N, 4) points moved by the planar transform A (intensity kept)."""
    return transform_points(A, points_lidar).astype(np.float32, copy=False)


def augmented_relative_motion(T_2_from_1: np.ndarray, A: np.ndarray) -> np.ndarray:
    """The pair's relative motion after augmenting both scans with A: A T A^-1."""
    return A @ T_2_from_1 @ np.linalg.inv(A)
