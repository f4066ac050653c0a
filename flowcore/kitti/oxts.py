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
