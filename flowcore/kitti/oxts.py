"""KITTI GPS/IMU (``oxts/NNNN.txt``): 30 values a line, and the devkit's poses from them.

Columns 0-5 are lat (deg), lon (deg), alt (m), roll, pitch, yaw (rad); the rest are
velocities, accelerations, rates and fix quality, kept as read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowcore.conventions import invert_se3, se3_from_xyz_rpy
from flowcore.errors import DataFormatError
from flowcore.kitti._textio import numbered_lines, parse_floats

OXTS_FIELDS = 30
EARTH_RADIUS_M = 6378137.0  # as in the devkit's latlonToMercator.m


def read_oxts(path: str | Path) -> np.ndarray:
    """(T, 30) float64; DataFormatError naming the line for a wrong count or a non-number."""
    p = Path(path)
    rows = []
    for line, tokens in numbered_lines(p):
        if len(tokens) != OXTS_FIELDS:
            raise DataFormatError(
                p, f"expected {OXTS_FIELDS} numbers, got {len(tokens)}", line=line
            )
        rows.append(parse_floats(tokens, p, line, what="oxts"))
    return np.asarray(rows, dtype=np.float64).reshape(-1, OXTS_FIELDS)


def oxts_to_poses(oxts: np.ndarray) -> np.ndarray:
    """T_world_from_imu (T, 4, 4) per frame, the world being the IMU of frame 0.

    Follows the devkit's convertOxtsToPose.m: a Mercator projection with the scale of the
    first latitude, altitude as z, R = Rz(yaw) Ry(pitch) Rx(roll), then left-multiplied by
    the inverse of the first pose so that frame 0 is the identity.
    """
    ox = np.asarray(oxts, dtype=np.float64)
    if ox.ndim != 2 or ox.shape[1] < 6 or len(ox) == 0:
        raise ValueError(
            f"oxts must be (T>=1, 30) (at least lat, lon, alt, roll, pitch, yaw), got {ox.shape}"
        )
    lat, lon, alt = ox[:, 0], ox[:, 1], ox[:, 2]
    scale = np.cos(lat[0] * np.pi / 180.0)
    tx = scale * EARTH_RADIUS_M * lon * np.pi / 180.0
    ty = scale * EARTH_RADIUS_M * np.log(np.tan((90.0 + lat) * np.pi / 360.0))
    poses = np.stack(
        [
            se3_from_xyz_rpy(x, y, z, r, p, yw)
            for x, y, z, r, p, yw in zip(tx, ty, alt, ox[:, 3], ox[:, 4], ox[:, 5], strict=True)
        ]
    )
    return invert_se3(poses[0]) @ poses


def poses_to_oxts(
    T_world_from_imu: np.ndarray,
    *,
    lat0_deg: float = 49.011,
    lon0_deg: float = 8.423,
    alt0_m: float = 112.0,
) -> np.ndarray:
    """(T, 30) oxts rows whose :func:`oxts_to_poses` are ``inv(P[0]) @ P`` (the inverse of
    the devkit's projection), frame 0 at ``lat0_deg``, ``lon0_deg``, ``alt0_m`` and level;
    the columns after yaw are zero. For writing test drives from known poses.
    """
    P = np.asarray(T_world_from_imu, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4) or len(P) == 0:
        raise ValueError(f"T_world_from_imu must be (T>=1, 4, 4), got {P.shape}")
    scale = np.cos(lat0_deg * np.pi / 180.0)
    x0 = scale * EARTH_RADIUS_M * lon0_deg * np.pi / 180.0
    y0 = scale * EARTH_RADIUS_M * np.log(np.tan((90.0 + lat0_deg) * np.pi / 360.0))
    A = np.eye(4)
    A[:3, 3] = (x0, y0, alt0_m)
    absolute = A @ invert_se3(P[0]) @ P
    x, y, z = absolute[:, 0, 3], absolute[:, 1, 3], absolute[:, 2, 3]
    R = absolute[:, :3, :3]
    out = np.zeros((len(P), OXTS_FIELDS))
    out[:, 0] = 360.0 / np.pi * np.arctan(np.exp(y / (scale * EARTH_RADIUS_M))) - 90.0
    out[:, 1] = x / (scale * EARTH_RADIUS_M) * 180.0 / np.pi
    out[:, 2] = z
    out[:, 3] = np.arctan2(R[:, 2, 1], R[:, 2, 2])  # roll
    out[:, 4] = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))  # pitch
    out[:, 5] = np.arctan2(R[:, 1, 0], R[:, 0, 0])  # yaw
    return out
