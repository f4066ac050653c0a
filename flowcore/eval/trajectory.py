"""Trajectories from per-pair rigid motions, and lidar poses as KITTI camera poses.

The grid pipeline fits one SE(2) motion ``T_2_from_1`` per frame pair (Section V-A of the
paper); the odometry metrics need poses. Names follow :mod:`flowcore.conventions`:
``T_2_from_1 = inv(T_world_from_lidar_2) @ T_world_from_lidar_1``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flowcore.conventions import invert_se3


def se2_to_se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Lift a planar rigid motion to 4x4: rotation about z, translation in x-y.

    A top-view fit observes neither z nor roll nor pitch, so those are zero (identity).

    Args:
        R: (2, 2) rotation (orthonormal, det +1, tolerance 1e-4 for float32 fits).
        t: (2,) translation, metres.

    Returns:
        (4, 4) float64 transform.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape != (2, 2) or t.shape != (2,):
        raise ValueError(f"expected R (2,2) and t (2,), got {R.shape} and {t.shape}")
    if np.abs(R.T @ R - np.eye(2)).max() > 1e-4 or np.linalg.det(R) < 0:
        raise ValueError(f"R is not a rotation: {R.tolist()}")
    T = np.eye(4)
    T[:2, :2] = R
    T[:2, 3] = t
    return T


def chain_poses(
    T_next_from_this_list: Sequence[np.ndarray] | np.ndarray, T_world_from_lidar_0: np.ndarray
) -> np.ndarray:
    """Accumulate pair motions into poses.

    ``T_world_from_lidar_{i+1} = T_world_from_lidar_i @ inv(T_{i+1}_from_i)``.

    Args:
        T_next_from_this_list: (T-1, 4, 4) motions ``T_{i+1}_from_i``, one per consecutive pair.
        T_world_from_lidar_0: (4, 4) pose of the first frame.

    Returns:
        (T, 4, 4) ``T_world_from_lidar`` of every frame.
    """
    motions = np.asarray(T_next_from_this_list, dtype=np.float64).reshape(-1, 4, 4)
    T0 = np.asarray(T_world_from_lidar_0, dtype=np.float64)
    if T0.shape != (4, 4):
        raise ValueError(f"expected T_world_from_lidar_0 (4,4), got {T0.shape}")
    poses = np.empty((len(motions) + 1, 4, 4))
    poses[0] = T0
    this_from_next = invert_se3(motions)
    for i, T in enumerate(this_from_next):
        poses[i + 1] = poses[i] @ T
    return poses


def relative_motions(T_world_from_lidar: np.ndarray) -> np.ndarray:
    """Inverse of :func:`chain_poses`: (T, 4, 4) poses -> (T-1, 4, 4) ``T_{i+1}_from_i``."""
    P = np.asarray(T_world_from_lidar, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise ValueError(f"expected (T,4,4) poses, got {P.shape}")
    return invert_se3(P[1:]) @ P[:-1]


def lidar_to_cam0_poses(
    T_world_from_lidar: np.ndarray, T_cam0_from_lidar: np.ndarray
) -> np.ndarray:
    """Lidar poses -> KITTI ``poses/NN.txt`` poses: cam0 frames in the first cam0 frame.

    KITTI's world is the cam0 frame of frame 0, and ``T_world_from_lidar = P_i @ Tr``
    (DESIGN.md). So ``P_i = T_cam0_0_from_world' @ T_world'_from_lidar_i @ inv(Tr)`` with
    ``T_cam0_0_from_world' = Tr @ inv(T_world'_from_lidar_0)`` for any world' of ours:

        P_i = Tr @ inv(T_world_from_lidar_0) @ T_world_from_lidar_i @ inv(Tr)

    Args:
        T_world_from_lidar: (T, 4, 4) lidar poses in any world frame.
        T_cam0_from_lidar: (4, 4) ``Tr`` from the sequence's calib.txt (velodyne -> cam0).

    Returns:
        (T, 4, 4) ``T_world_from_cam0`` with the first one the identity.
    """
    P = np.asarray(T_world_from_lidar, dtype=np.float64)
    Tr = np.asarray(T_cam0_from_lidar, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4) or Tr.shape != (4, 4):
        raise ValueError(f"expected (T,4,4) poses and (4,4) Tr, got {P.shape} and {Tr.shape}")
    return Tr @ invert_se3(P[0]) @ P @ invert_se3(Tr)


def cam0_to_lidar_poses(T_world_from_cam0: np.ndarray, T_cam0_from_lidar: np.ndarray) -> np.ndarray:
    """KITTI camera poses -> (T, 4, 4) ``T_world_from_lidar = P_i @ Tr`` (world = first cam0)."""
    P = np.asarray(T_world_from_cam0, dtype=np.float64)
    Tr = np.asarray(T_cam0_from_lidar, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4) or Tr.shape != (4, 4):
        raise ValueError(f"expected (T,4,4) poses and (4,4) Tr, got {P.shape} and {Tr.shape}")
    return P @ Tr
