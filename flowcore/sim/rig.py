"""The twin's sensor rig: KITTI-like camera calibration and the lidar.

The projection matrices and ``Tr`` are the published KITTI odometry calibration of
sequences 00-02 (drive 2011_10_03: P2 fx = fy = 718.856, cx = 607.1928, cy = 185.2157 for
1241 x 376 images), with the rotation of ``Tr`` projected onto the nearest rotation so
that inverting it is exact. The lidar stands 1.73 m above the road
(:data:`flowcore.conventions.LIDAR_HEIGHT_M`).
"""

from __future__ import annotations

import numpy as np

from flowcore.kitti.calib import OdometryCalib

IMAGE_SIZE_WH = (1241, 376)

_FX, _CX, _CY = 718.856, 607.1928, 185.2157


def _P(tx: float, ty: float, tz: float) -> np.ndarray:
    return np.array([[_FX, 0.0, _CX, tx], [0.0, _FX, _CY, ty], [0.0, 0.0, 1.0, tz]])


def _tr() -> np.ndarray:
    rows = [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
    ]
    T = np.eye(4)
    T[:3, :4] = rows
    u, _, vt = np.linalg.svd(T[:3, :3])
    T[:3, :3] = u @ vt
    return T


TWIN_CALIB = OdometryCalib(
    P0=_P(0.0, 0.0, 0.0),
    P1=_P(-386.1448, 0.0, 0.0),
    P2=_P(45.38225, -0.1130887, 0.003779761),
    P3=_P(-337.2877, 2.369057, 0.004915215),
    T_cam0_from_lidar=_tr(),
)
