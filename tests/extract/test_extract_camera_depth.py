"""The camera extraction with the lidar's depth (issue 20): on a synthetic scene a person
can check by hand, a car ahead driving at the ego's speed has zero flow, which lies on
its epipolar line (the epipolar test cannot see it), but its depth does not shrink by
the ego's 1 m as the static world's does, so the depth test finds it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flowcore.camera.extract import (
    ADAPTIVE_CAMERA,
    CameraExtractConfig,
    extract_camera_motions,
)
from flowcore.camera.fundamental import dense_epipolar_error
from flowcore.extract.camera_depth import (
    depth_change_residual,
    kabsch,
    pnp_motion,
    rigid_fit_3d,
    rigid_flow,
    scan_depth_image,
)

H, W, F_PX = 120, 200, 100.0
K = np.array([[F_PX, 0.0, 100.0], [0.0, F_PX, 60.0], [0.0, 0.0, 1.0]])
CAM_HEIGHT = 1.5  # the ground is the plane y = +1.5 m (camera y points down)
WALL_Z = 40.0
EGO_T = np.array([0.0, 0.0, -1.0])  # T_cam_2_from_1: the camera drives 1 m forward
# the car ahead: its rear face at z = 10 m, x in [-1.5, 1.5], y in [-0.5, 1.5]
CAR_Z, CAR_X, CAR_Y = 10.0, (-1.5, 1.5), (-0.5, 1.5)


def _render(car_z: float, wall_z: float) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H, W) m, car mask (H, W) bool) of the scene: ground, a wall, the car."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    x, y = (u - K[0, 2]) / F_PX, (v - K[1, 2]) / F_PX  # ray (x, y, 1)
    depth = np.full((H, W), wall_z)
    with np.errstate(divide="ignore"):
        ground = np.where(y > 0, CAM_HEIGHT / y, np.inf)
    depth = np.minimum(depth, ground)
    on_car = (
        (x * car_z >= CAR_X[0])
        & (x * car_z <= CAR_X[1])
        & (y * car_z >= CAR_Y[0])
        & (y * car_z <= CAR_Y[1])
        & (car_z < depth)
    )
    depth[on_car] = car_z
    return depth, on_car


def _scene():
    """flow (2, H, W) of pair (1, 2), depth_1, depth_2 and the car's mask. Static points
    move by the ego motion; the car keeps its place in the camera (it drives along)."""
    d1, car = _render(CAR_Z, WALL_Z)
    d2, _ = _render(CAR_Z, WALL_Z - 1.0)
    flow = rigid_flow(d1, K, np.eye(3), EGO_T)
    flow[:, car] = 0.0
    return flow, d1, d2, car


def _ground(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool, the pixels that see the ground plane (what the scan's ground test
    gives on real data, flowcore.extract.camera_depth.scan_ground_image)."""
    v = np.mgrid[0:H, 0:W][0].astype(np.float64)
    y = (v - K[1, 2]) / F_PX
    return (y > 0) & np.isclose(depth * y, CAM_HEIGHT)


def test_rigid_flow_of_a_point_ahead_is_its_expansion():
    # a point 1 m right of the axis at 10 m goes to 9 m: u = 100 + 100 * 1/9 vs 1/10
    depth = np.full((H, W), np.nan)
    depth[60, 110] = 10.0
    f = rigid_flow(depth, K, np.eye(3), EGO_T)
    assert f[0, 60, 110] == pytest.approx(100.0 / 9.0 - 10.0)
    assert f[1, 60, 110] == pytest.approx(0.0)
    assert np.isnan(f[0, 0, 0])


def test_the_car_ahead_is_on_its_epipolar_lines_but_off_in_depth():
    flow, d1, d2, car = _scene()
    from flowcore.camera.odometry import fundamental_np

    F = fundamental_np(K, np.eye(3), EGO_T)
    err = dense_epipolar_error(flow, F)
    # zero flow lies on every epipolar line through x1 (up to rounding at the epipole)
    assert np.nanmax(err[car]) < 0.01
    res = depth_change_residual(flow, d1, d2, K, np.eye(3), EGO_T)
    # the car: predicted at 9 m, seen at 10 m: 1/9 off; the wall: 0. The ground's depth
    # changes by up to 25 % per row near the horizon, so a pixel-rounded x1 + flow is
    # off there by up to a few per cent (why no level takes ground pixels on real data)
    wall = ~car & (d1 == WALL_Z)
    assert np.nanmax(res[wall]) < 1e-9
    assert np.allclose(res[car], 1.0 / 9.0)
    assert np.nanmedian(res[~car & ~wall]) < 0.015


def test_depth_finds_the_car_the_epipolar_test_cannot():
    flow, d1, d2, car = _scene()
    without = extract_camera_motions(flow, K, depth=3, config=ADAPTIVE_CAMERA)
    assert len(without) == 1  # the car stays in level 0
    assert without[0].mask[car].all()
    ex = extract_camera_motions(
        flow, K, depth=3, config=ADAPTIVE_CAMERA, depth_1=d1, depth_2=d2, ground_1=_ground(d1)
    )
    assert len(ex) == 2
    lv = ex[1]
    iou = (lv.mask & car).sum() / (lv.mask | car).sum()
    assert iou > 0.95
    assert not ex[0].mask[car].any()
    # level 0's metric motion is the ego's; the car's is the identity (it drives along)
    assert np.allclose(ex[0].t_m, EGO_T, atol=1e-3)  # PnP: to a millimetre
    assert np.allclose(lv.t_m, 0.0, atol=1e-6)
    assert np.allclose(lv.R, np.eye(3), atol=1e-6)
    assert ex.depth_threshold_rel == pytest.approx(ADAPTIVE_CAMERA.depth_threshold_rel)


def test_ground_pixels_are_no_level():
    flow, d1, d2, car = _scene()
    ground = _ground(d1) | car
    ex = extract_camera_motions(
        flow, K, depth=3, config=ADAPTIVE_CAMERA, depth_1=d1, depth_2=d2, ground_1=ground
    )
    assert len(ex) == 1  # the car is declared ground here: no level may take it


def test_a_static_scene_with_depth_has_no_mover():
    d1, _ = _render(CAR_Z, WALL_Z)
    d2, _ = _render(CAR_Z - 1.0, WALL_Z - 1.0)  # the "car" is a static box now
    flow = rigid_flow(d1, K, np.eye(3), EGO_T)
    ex = extract_camera_motions(
        flow, K, depth=3, config=ADAPTIVE_CAMERA, depth_1=d1, depth_2=d2, ground_1=_ground(d1)
    )
    assert len(ex) == 1
    # the far ground (depth changing fast across rows) leaves level 0, but forms no level
    assert ex[0].mask.sum() > 0.8 * ex.n_weighted_cells


def test_pnp_recovers_a_known_motion():
    d1, _ = _render(CAR_Z, WALL_Z)
    a = np.radians(2.0)
    R = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    t = np.array([0.1, 0.02, -0.9])
    flow = rigid_flow(d1, K, R, t)
    fit = pnp_motion(flow, d1, K, np.ones((H, W), bool), threshold_px=0.5)
    assert np.allclose(fit.R, R, atol=1e-6)
    assert np.allclose(fit.t, t, atol=1e-5)


def test_kabsch_and_ransac_fit_a_rigid_motion_despite_outliers():
    rng = np.random.default_rng(0)
    X1 = rng.uniform(-5, 5, (200, 3)) + [0, 0, 20]
    a = np.radians(10.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    t = np.array([0.5, -0.2, 1.0])
    X2 = X1 @ R.T + t
    Rk, tk = kabsch(X1, X2)
    assert np.allclose(Rk, R, atol=1e-9) and np.allclose(tk, t, atol=1e-9)
    X2[:40] += rng.uniform(2, 4, (40, 3))  # 20 % outliers, >= 2 m off
    Rr, tr, inl = rigid_fit_3d(X1, X2, threshold_rel=0.01)
    assert np.allclose(Rr, R, atol=1e-9) and np.allclose(tr, t, atol=1e-9)
    assert not inl[:40].any() and inl[40:].all()


def test_scan_depth_interpolates_between_rings_exactly_on_a_plane():
    # a "scan" of the ground plane y = 1.5 m: every 4th row, every column
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    truth = np.where(v > K[1, 2], CAM_HEIGHT * F_PX / np.maximum(v - K[1, 2], 1e-9), np.nan)
    rows = (v > K[1, 2] + 2) & (v % 4 == 0)
    z = truth[rows]
    pts_cam = np.stack([(u[rows] - K[0, 2]) * z / F_PX, (v[rows] - K[1, 2]) * z / F_PX, z], 1)
    depth = scan_depth_image(pts_cam, np.eye(4), K, (H, W), fill_px=0, occlusion_px=0)
    # rings whose depths agree within 25 % (interp_rel), from 16 rows below the horizon
    between = (v > K[1, 2] + 20) & (v < H - 4) & (v % 4 != 0)
    assert np.isfinite(depth[between]).all()
    assert np.allclose(depth[between], truth[between], rtol=1e-9)


def test_scan_depth_drops_points_hidden_behind_a_nearer_one():
    pts = np.array([[0.0, 0.0, 10.0], [0.01, 0.0, 30.0]])  # 0.1 px apart on the image
    pts[1, 0] = 1.0 * 30.0 / F_PX  # 1 px to the right, far behind
    depth = scan_depth_image(pts, np.eye(4), K, (H, W), fill_px=0, max_gap_rows=0)
    assert depth[60, 100] == pytest.approx(10.0)
    assert np.isnan(depth[60, 101])


@pytest.mark.parametrize(
    "kw",
    [
        {"depth_threshold_rel": 0.0},
        {"depth_threshold_rel": 0.2, "depth_threshold_ceil_rel": 0.1},
        {"mover_evidence": "colour"},
        {"min_component_share": 1.5},
        {"min_depth_points": 2},
    ],
)
def test_bad_depth_config_is_refused(kw):
    with pytest.raises(ValueError):
        replace(CameraExtractConfig(), **kw)


def test_one_depth_alone_is_refused():
    flow, d1, _, _ = _scene()
    with pytest.raises(ValueError, match="both"):
        extract_camera_motions(flow, K, depth=2, depth_1=d1)


def test_scan_ground_image_flags_the_road_not_the_box_on_it():
    # lidar frame (x forward, y left, z up, sensor 1.73 m above a flat road); the camera
    # looks along lidar x: camera (x, y, z) = (-y, -z, x)
    T = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=np.float64)
    xs, ys = np.meshgrid(np.arange(3.0, 40.0, 0.1), np.arange(-10.0, 10.0, 0.1))
    road = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -1.73)], 1)
    bz, by = np.meshgrid(np.arange(-1.7, 0.0, 0.05), np.arange(-1.0, 1.0, 0.05))
    box = np.stack([np.full(bz.size, 12.0), by.ravel(), bz.ravel()], 1)  # a wall 12 m ahead
    pts = np.concatenate([road, box])
    pts = np.concatenate([pts, np.zeros((len(pts), 1))], 1)
    from flowcore.extract.camera_depth import scan_ground_image

    ground = scan_ground_image(pts, T, K, (H, W))
    depth = scan_depth_image(pts, T, K, (H, W))
    on_box = np.isclose(depth, 12.0, atol=0.05)
    v, u = np.mgrid[0:H, 0:W]
    # the box spans u = 100 -/+ 100 * 1 / 12 = 91.7 .. 108.3; the depth fill (2 px) bleeds
    # its depth onto the road beside it, which the ground test rightly calls ground
    inner = (u >= 93) & (u <= 107)
    high = on_box & inner & (v < K[1, 2] + F_PX * (1.73 - 0.5) / 12.0)
    assert high.sum() > 100 and not ground[high].any()  # >= 0.5 m up the box: no ground
    near_road = (depth < 10.0) & ~on_box
    assert near_road.sum() > 1000 and ground[near_road].all()
