"""Pair motions -> poses, and lidar poses -> KITTI camera poses."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import invert_se3, se3_from_xyz_rpy
from flowcore.eval.trajectory import (
    cam0_to_lidar_poses,
    chain_poses,
    lidar_to_cam0_poses,
    relative_motions,
    se2_to_se3,
)

# KITTI-like Tr: cam x = -lidar y, cam y = -lidar z, cam z = lidar x, plus an offset
TR = np.array([[0.0, -1, 0, 0.01], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1]])


def rot2(theta: float) -> np.ndarray:
    return np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def test_se2_to_se3_moves_points_in_the_plane():
    T = se2_to_se3(rot2(np.pi / 2), np.array([1.0, 2.0]))
    # (1, 0, 5) turned 90 deg -> (0, 1, 5), then shifted by (1, 2): z untouched
    np.testing.assert_allclose(T @ [1, 0, 5, 1], [1, 3, 5, 1], atol=1e-15)
    with pytest.raises(ValueError, match="not a rotation"):
        se2_to_se3(np.diag([1.0, -1.0]), np.zeros(2))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        se2_to_se3(np.eye(3), np.zeros(2))


def test_chain_four_quarter_turns_drives_a_square():
    # The car drives 1 m forward, then turns 90 deg left: T_this_from_next = [Rz(90) | (1, 0)].
    step = se2_to_se3(rot2(np.pi / 2), np.array([1.0, 0.0]))
    poses = chain_poses([invert_se3(step)] * 4, np.eye(4))
    assert poses.shape == (5, 4, 4)
    np.testing.assert_allclose(
        poses[:, :2, 3], [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], atol=1e-12
    )
    np.testing.assert_allclose(poses[4], np.eye(4), atol=1e-12)


def test_chain_composed_with_relative_motions_is_identity():
    rng = np.random.default_rng(0)
    poses = np.stack(
        [se3_from_xyz_rpy(*rng.normal(size=3) * 5, *rng.normal(size=3)) for _ in range(7)]
    )
    motions = relative_motions(poses)
    # the DESIGN.md convention: T_2_from_1 = inv(T_world_from_lidar_2) @ T_world_from_lidar_1
    np.testing.assert_allclose(motions[0], invert_se3(poses[1]) @ poses[0], atol=1e-12)
    np.testing.assert_allclose(chain_poses(motions, poses[0]), poses, atol=1e-10)


def test_lidar_forward_is_camera_forward_z():
    lidar = np.stack([np.eye(4), se3_from_xyz_rpy(1.0, 0, 0, 0, 0, 0)])
    cam = lidar_to_cam0_poses(lidar, TR)
    np.testing.assert_allclose(cam[0], np.eye(4), atol=1e-15)
    np.testing.assert_allclose(cam[1][:3, 3], [0, 0, 1], atol=1e-15)  # KITTI drives along +z
    np.testing.assert_allclose(cam[1][:3, :3], np.eye(3), atol=1e-15)


def test_cam0_lidar_round_trip_in_any_world():
    rng = np.random.default_rng(1)
    cam = np.stack(
        [se3_from_xyz_rpy(*rng.normal(size=3), *(0.1 * rng.normal(size=3))) for _ in range(5)]
    )
    cam = invert_se3(cam[0]) @ cam  # KITTI: the first camera pose is the identity
    lidar = cam0_to_lidar_poses(cam, TR)
    np.testing.assert_allclose(lidar_to_cam0_poses(lidar, TR), cam, atol=1e-12)
    # a different lidar world (any left factor) gives the same camera poses
    W = se3_from_xyz_rpy(100, -50, 3, 0.1, 0.2, 2.0)
    np.testing.assert_allclose(lidar_to_cam0_poses(W @ lidar, TR), cam, atol=1e-10)
