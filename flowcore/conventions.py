"""Frames, axes and units, stated once.

Lidar frame (KITTI Velodyne): x forward, y left, z up, metres.

Transforms are 4x4 homogeneous matrices named ``T_a_from_b``: ``p_a = T_a_from_b @ p_b``.
KITTI ``poses/NN.txt`` holds ``T_world_from_cam0``; the lidar pose is
``T_world_from_lidar = T_world_from_cam0 @ T_cam0_from_lidar`` with ``Tr`` from calib.

Grid (see :class:`flowcore.grid.spec.GridSpec`): square, centred on the sensor. Image rows
run along -x (forward is up), columns along -y (left is left). Continuous cell coordinates
put the centre of cell (row r, column c) at (c, r). Tensors are (B, C, H, W).

Flow: (B, 2, H, W) in cells; channel 0 is the displacement along columns, channel 1 along
rows (the order of ``grid_sample`` and torchvision's RAFT). ``flow_2_from_1`` is sampled at
frame-1 cells and points to where that cell's content lies in frame 2.

Masks: 1 = valid / static / visible, 0 = invalid / moving / occluded.

Time: KITTI scans come at 10 Hz, ``FRAME_DT_S = 0.1``.
"""

from __future__ import annotations

import numpy as np

FRAME_DT_S = 0.1
LIDAR_HEIGHT_M = 1.73  # HDL-64E mounting height above the road in KITTI


def invert_se3(T_a_from_b: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (..., 4, 4) -> T_b_from_a, without a general inverse."""
    T = np.asarray(T_a_from_b, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"expected (...,4,4) transforms, got {T.shape}")
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T_a_from_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points (extra columns are passed through)."""
    pts = np.asarray(points_b)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"expected (N,>=3) points, got {pts.shape}")
    T = np.asarray(T_a_from_b, dtype=np.float64)
    xyz = pts[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    if pts.shape[1] == 3:
        return xyz.astype(pts.dtype, copy=False)
    out = pts.copy()
    out[:, :3] = xyz
    return out


def se3_from_xyz_rpy(
    x: float, y: float, z: float, roll: float, pitch: float, yaw: float
) -> np.ndarray:
    """4x4 transform from translation (m) and roll/pitch/yaw (rad), R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry @ Rx
    T[:3, 3] = (x, y, z)
    return T


def yaw_of(T: np.ndarray) -> float:
    """Heading (rad) of a transform's x axis in the parent's x-y plane."""
    return float(np.arctan2(T[1, 0], T[0, 0]))
