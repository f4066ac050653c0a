"""Five-point odometry from the twin's ground-truth flow, and the camera <-> lidar frames."""

from __future__ import annotations

import numpy as np

from flowcore.camera.odometry import (
    camera_motion_from_lidar,
    direction_error_deg,
    five_point_motion,
    lidar_motion_from_camera,
    odometry_from_flow,
    reference_translation_norm,
    rotation_error_deg,
)
from flowcore.conventions import invert_se3, se3_from_xyz_rpy

FRAMES = (645, 167, 1300)  # a turn with crossing cars, a straight road, a straight road


def test_five_point_recovers_the_ego_motion_from_ground_truth_flow(twin_pair):
    for i in FRAMES:
        p = twin_pair(i)
        fit = five_point_motion(p.gt.flow, p.K)  # every pixel: movers are RANSAC outliers
        rot = rotation_error_deg(fit.R, p.T_cam[:3, :3])
        tdir = direction_error_deg(fit.t_unit, p.T_cam[:3, 3])
        print(f"frame {i}: rotation error {rot:.4f} deg, translation direction {tdir:.4f} deg")
        assert rot < 0.1 and tdir < 1.0
        assert abs(np.linalg.norm(fit.t_unit) - 1.0) < 1e-9 and fit.parallax_px > 1.0


def test_odometry_in_the_lidar_frame_matches_the_poses(twin_pair):
    p = twin_pair(645)
    norm = reference_translation_norm(p.T_lidar, p.T_cam_from_lidar)
    odo = odometry_from_flow(
        p.gt.flow, p.K, p.T_cam_from_lidar, reference_norm_m=norm, static_mask=p.gt.moving_mask == 1
    )
    assert np.isclose(np.linalg.norm(odo.T_cam_2_from_1[:3, 3]), norm)
    d = invert_se3(odo.T_lidar_2_from_1) @ p.T_lidar
    assert np.linalg.norm(d[:3, 3]) < 0.01 and rotation_error_deg(d[:3, :3], np.eye(3)) < 0.05


def test_camera_lidar_round_trip():
    T_cl = se3_from_xyz_rpy(0.06, -0.05, -0.29, -1.57, 0.01, -1.56)
    T_l = se3_from_xyz_rpy(0.9, 0.05, 0.01, 0.001, -0.002, 0.03)
    T_c = camera_motion_from_lidar(T_l, T_cl)
    assert np.allclose(lidar_motion_from_camera(T_c, T_cl), T_l)
    # a pure lidar translation is a camera translation of the same length
    T_t = se3_from_xyz_rpy(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert np.isclose(reference_translation_norm(T_t, T_cl), 1.0)
