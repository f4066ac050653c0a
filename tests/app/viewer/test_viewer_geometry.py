"""Scene geometry: frames and orientations a person can check by hand, and precision far away."""

from __future__ import annotations

import numpy as np
import pytest

from app.viewer import geometry as g
from flowcore.conventions import se3_from_xyz_rpy
from flowcore.frame import Boxes
from flowcore.grid.spec import GridSpec


def rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, x, y, z = wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return R @ v


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0, np.pi])
def test_quaternion_of_a_yaw_rotation(yaw):
    R = se3_from_xyz_rpy(0, 0, 0, 0, 0, yaw)[:3, :3]
    q = g.wxyz_from_R(R)
    np.testing.assert_allclose(
        rotate(q, np.array([1.0, 0, 0])), [np.cos(yaw), np.sin(yaw), 0], atol=1e-12
    )
    np.testing.assert_allclose(abs(q @ g.yaw_wxyz(yaw)), 1.0, atol=1e-12)


def test_ground_texture_lies_like_the_grid():
    # viser draws image column +1 along local +x and row +1 along local +y (plane flipped by pi
    # about x); the grid's columns run along lidar -y and its rows along lidar -x.
    q = g.wxyz_from_R(g.R_LIDAR_FROM_IMAGE_PLANE)
    spec = GridSpec(extent_m=60.0, cell_m=0.15)
    corner_xy = spec.colrow_to_xy(np.array([0.0, 0.0]))  # top-left cell: forward-left
    assert corner_xy[0] > 0 and corner_xy[1] > 0
    np.testing.assert_allclose(
        rotate(q, np.array([1.0, 0, 0])), [0, -1, 0], atol=1e-12
    )  # columns -> -y
    np.testing.assert_allclose(
        rotate(q, np.array([0, 1.0, 0])), [-1, 0, 0], atol=1e-12
    )  # rows -> -x
    # image top-left (local -w/2, -h/2) lands forward-left, where the grid's cell (0, 0) is
    np.testing.assert_allclose(rotate(q, np.array([-30.0, -30.0, 0])), [30, 30, 0], atol=1e-9)


def test_box_edges_are_the_twelve_edges_of_the_rotated_box():
    b = Boxes(
        np.array([[10.0, 5.0, -1.0]]),
        np.array([[4.0, 2.0, 1.5]]),
        np.array([np.pi / 2]),
        np.array([3]),
        np.array(["Car"], dtype=object),
    )
    segs = g.box_segments(b)
    assert segs.shape == (12, 2, 3)
    lengths = np.sort(np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1))
    np.testing.assert_allclose(lengths, [1.5] * 4 + [2.0] * 4 + [4.0] * 4, atol=1e-6)
    pts = segs.reshape(-1, 3)
    # yaw 90 deg: the 4 m length runs along y
    np.testing.assert_allclose(
        [np.ptp(pts[:, 0]), np.ptp(pts[:, 1]), np.ptp(pts[:, 2])], [2.0, 4.0, 1.5], atol=1e-6
    )
    np.testing.assert_allclose(pts.mean(axis=0), [10, 5, -1], atol=1e-6)


def test_trajectories_far_from_the_origin_keep_millimetres_near_the_car():
    # 12 km into a drive: float32 world coordinates would step by ~1 mm, float16 by 8 m.
    far = 12_345.678
    T_world_from_current = se3_from_xyz_rpy(far, -far / 2, 3.0, 0, 0, 0.7)
    nearby_world = (T_world_from_current @ np.array([1.234, -0.567, 0.0, 1.0]))[:3]
    local = g.to_frame(np.linalg.inv(T_world_from_current), nearby_world[None])[0]
    np.testing.assert_allclose(local, [1.234, -0.567, 0.0], atol=2e-6)
    naive = nearby_world.astype(np.float16).astype(np.float64)
    assert np.abs(naive - nearby_world).max() > 1.0  # what viser's float16 default would lose


def test_polyline_and_subsample():
    p = np.arange(12, dtype=float).reshape(4, 3)
    seg = g.polyline(p)
    assert seg.shape == (3, 2, 3) and (seg[1, 0] == p[1]).all() and (seg[1, 1] == p[2]).all()
    assert g.polyline(p[:1]).shape == (0, 2, 3)
    idx = g.subsample(1000, 10)
    assert len(idx) == 10 and idx[0] == 0 and idx[-1] == 999
    assert (g.subsample(5, 10) == np.arange(5)).all()


def test_motion_colours_follow_the_mask_of_the_points_cell():
    spec = GridSpec(extent_m=3.0, cell_m=1.0)  # 3 x 3 cells
    mask = np.ones((3, 3))
    mask[1, 1] = 0.0  # the sensor's cell is moving
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [10.0, 0.0, 0.0]])
    c = g.motion_colours(pts, mask, spec)
    assert (
        tuple(c[0]) == tuple(g.MOVING_RGB)
        and tuple(c[1]) == tuple(g.STATIC_RGB)
        and tuple(c[2]) == tuple(g.OUTSIDE_RGB)
    )


def test_flow_arrows_go_from_the_static_prediction_to_the_flow_target(state):
    r = state.pair("09", 2).result
    segs, cols = g.flow_arrows(r, z_m=0.0, max_arrows=50)
    n_moving = int(((r.motion_mask < 0.5) & r.occupancy_1).sum())
    assert len(segs) == min(50, n_moving) and cols.shape == segs.shape
    if len(segs):
        length_cells = np.linalg.norm(segs[:, 1, :2] - segs[:, 0, :2], axis=1) / r.spec.cell_m
        rows, cols_ = np.nonzero((r.motion_mask < 0.5) & r.occupancy_1)
        k = g.subsample(len(rows), 50)
        expected = np.linalg.norm(r.compensated_flow[:, rows[k], cols_[k]], axis=0)
        np.testing.assert_allclose(length_cells, expected, rtol=1e-4, atol=1e-4)
