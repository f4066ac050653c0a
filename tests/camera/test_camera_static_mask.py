"""The static mask (8-point reference mask >= 0.5) and the per-pair odometry of the eval."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.camera.flows import CameraPairFlow, gt_camera_flow
from flowcore.camera.odometry import reference_translation_norm, rotation_error_deg
from flowcore.camera.static_mask import STATIC_THRESHOLD, pair_odometry, static_mask
from flowcore.errors import DegenerateInputError

CROSSING = 645  # the crossing of tests/camera/conftest.py


def test_crossing_cars_leave_the_static_mask_and_the_motion_is_exact(twin_pair):
    p = twin_pair(CROSSING)
    flow = gt_camera_flow(p.gt)
    norm = reference_translation_norm(p.T_lidar, p.T_cam_from_lidar)
    mask, odo = pair_odometry(flow, p.K, p.T_cam_from_lidar, reference_norm_m=norm)
    moving = p.gt.moving_mask == 0
    finite = flow.weights > 0
    assert (mask.static == (finite & (mask.reference >= STATIC_THRESHOLD))).all()
    assert mask.static[finite & ~moving].mean() > 0.99  # the static world stays
    assert (~mask.static[moving]).mean() > 0.8  # cars 57 and 1 cross: off their lines
    err = np.linalg.inv(odo.T_lidar_2_from_1) @ p.T_lidar
    assert np.linalg.norm(err[:3, 3]) < 0.01
    assert rotation_error_deg(odo.T_lidar_2_from_1[:3, :3], p.T_lidar[:3, :3]) < 0.01
    assert odo.scale_m == pytest.approx(norm)


def test_zero_flow_is_degenerate(twin_pair):
    p = twin_pair(CROSSING)
    h, w = p.gt.moving_mask.shape
    still = CameraPairFlow(np.zeros((2, h, w), np.float32), np.ones((h, w), np.float32), "gt")
    with pytest.raises(DegenerateInputError, match="8-point"):
        static_mask(still)  # x2 = x1 everywhere: no fundamental matrix
    with pytest.raises(DegenerateInputError):
        pair_odometry(still, p.K, p.T_cam_from_lidar, reference_norm_m=0.0)
