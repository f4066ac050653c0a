"""Per-point ground truth: next-frame positions, velocities, instance ids, boxes."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import FRAME_DT_S, invert_se3, transform_points

FRAME = 300  # twin 09: a car, a cyclist and a pedestrian within 15 m


def _T_lidar_from_box(centre: np.ndarray, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = centre
    return T


@pytest.fixture(scope="module")
def frame_pair(twin09):
    points, gt = twin09.render(FRAME)
    return points, gt, twin09.boxes(FRAME), twin09.boxes(FRAME + 1)


def test_static_points_move_with_the_ego_exactly(twin09, frame_pair):
    points, gt, _, _ = frame_pair
    T_wl = twin09.T_world_from_lidar
    T_next_from_this = invert_se3(T_wl[FRAME + 1]) @ T_wl[FRAME]
    static = gt.instance_id == 0
    expected = transform_points(T_next_from_this, points[static, :3].astype(np.float64))
    np.testing.assert_allclose(gt.points_next_lidar[static], expected, atol=2e-5, rtol=0)
    assert not gt.velocity_world[static].any()


def test_agent_points_move_with_their_box(frame_pair):
    points, gt, boxes, boxes_next = frame_pair
    ids = np.unique(gt.instance_id[gt.instance_id > 0])
    assert len(ids) >= 3
    for inst in ids:
        m = gt.instance_id == inst
        k = np.flatnonzero(boxes.track_id == inst - 1)
        k1 = np.flatnonzero(boxes_next.track_id == inst - 1)
        if not len(k) or not len(k1):
            continue  # beyond the label range
        T0 = _T_lidar_from_box(boxes.centre_lidar[k[0]], boxes.yaw_rad[k[0]])
        T1 = _T_lidar_from_box(boxes_next.centre_lidar[k1[0]], boxes_next.yaw_rad[k1[0]])
        expected = transform_points(T1 @ invert_se3(T0), points[m, :3].astype(np.float64))
        # boxes stay upright in their lidar frame: exact up to the ego's roll and pitch (0 here)
        np.testing.assert_allclose(gt.points_next_lidar[m], expected, atol=1e-4, rtol=0)


def test_boxes_contain_their_agents_points(frame_pair):
    points, gt, boxes, _ = frame_pair
    checked = 0
    for k, tid in enumerate(boxes.track_id):
        m = gt.instance_id == tid + 1
        if not m.any():
            continue
        local = transform_points(
            invert_se3(_T_lidar_from_box(boxes.centre_lidar[k], boxes.yaw_rad[k])),
            points[m, :3].astype(np.float64),
        )
        assert np.all(np.abs(local) <= boxes.size_lwh[k] / 2 + 1e-4), (
            f"track {tid} ({boxes.cls[k]})"
        )
        checked += 1
    assert checked >= 3


def test_agent_velocity_matches_their_displacement(twin09, frame_pair):
    points, gt, _, _ = frame_pair
    moving = gt.instance_id > 0
    T_wl = twin09.T_world_from_lidar
    p0 = transform_points(T_wl[FRAME], points[moving, :3].astype(np.float64))
    p1 = transform_points(T_wl[FRAME + 1], gt.points_next_lidar[moving].astype(np.float64))
    # instantaneous velocity against the 0.1 s displacement: equal up to the turn and speed change
    np.testing.assert_allclose(gt.velocity_world[moving], (p1 - p0) / FRAME_DT_S, atol=0.3)
    assert np.linalg.norm(gt.velocity_world[moving], axis=1).max() > 1.0


def test_every_labelled_agent_hit_is_an_instance(frame_pair):
    points, gt, boxes, _ = frame_pair
    near = np.linalg.norm(points[:, :2], axis=1) < 70.0
    seen = set(np.unique(gt.instance_id[near & (gt.instance_id > 0)]) - 1)
    assert seen <= set(boxes.track_id.tolist())
    assert gt.instance_id.dtype == np.int32 and gt.velocity_world.dtype == np.float32


def test_last_frame_has_no_next(twin09):
    _, gt = twin09.render(5, last_index=5)
    assert np.isnan(gt.points_next_lidar).all()
    assert np.isfinite(gt.velocity_world).all()
