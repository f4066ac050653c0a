"""Ground truth on the grid and the rigid motion flow (numpy and torch)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flowcore.conventions import se3_from_xyz_rpy
from flowcore.frame import Frame, FrameGT
from flowcore.grid import GridSpec
from flowcore.grid.gt import GTConfig, ego_flow_cells, rasterise_gt, rigid_flow_cells
from flowcore.grid.spec import flow_cells_to_metres

SPEC = GridSpec()


def _rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def test_zero_motion_is_zero_flow():
    flow = rigid_flow_cells(np.eye(2), np.zeros(2), SPEC)
    assert flow.shape == (2, 400, 400)
    assert not flow.any()


def test_pure_translation_is_constant_flow_along_the_grid_axes():
    # 1.5 m forward (+x) is 10 cells up (-row); 0.3 m left (+y) is 2 cells left (-col)
    flow = rigid_flow_cells(np.eye(2), np.array([1.5, 0.3]), SPEC)
    np.testing.assert_allclose(flow[0], -2.0, atol=1e-9)
    np.testing.assert_allclose(flow[1], -10.0, atol=1e-9)


def test_rotation_flow_at_a_cell_by_hand():
    yaw = np.deg2rad(5.0)
    flow = rigid_flow_cells(_rot(yaw), np.zeros(2), SPEC)
    r, c = 66, 199  # centre at x = 30 - 66.5 * 0.15 = 20.025, y = 0.075
    x, y = SPEC.colrow_to_xy(np.array([[c, r]], float))[0]
    dx = np.cos(yaw) * x - np.sin(yaw) * y - x
    dy = np.sin(yaw) * x + np.cos(yaw) * y - y
    np.testing.assert_allclose(flow[:, r, c], [-dy / 0.15, -dx / 0.15], atol=1e-9)
    # the sensor's cell barely moves
    assert np.abs(flow[:, 200, 200]).max() < 0.1


def test_torch_and_numpy_agree_batched_and_keep_dtype():
    R = np.stack([_rot(0.02), _rot(-0.05)])
    t = np.array([[1.0, -0.4], [-2.0, 0.7]])
    ref = rigid_flow_cells(R, t, SPEC)
    assert ref.shape == (2, 2, 400, 400)
    out = rigid_flow_cells(torch.from_numpy(R), torch.from_numpy(t), SPEC)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float64
    np.testing.assert_allclose(out.numpy(), ref, atol=1e-9)
    out32 = rigid_flow_cells(torch.from_numpy(R).float(), torch.from_numpy(t).float(), SPEC)
    assert out32.dtype == torch.float32
    np.testing.assert_allclose(out32.numpy(), ref, atol=1e-3)
    # metres back: the displacement of each centre
    m = flow_cells_to_metres(ref[1], SPEC.cell_m)
    xy = SPEC.cell_centres_xy()
    moved = xy @ R[1].T + t[1]
    np.testing.assert_allclose(np.moveaxis(m, 0, -1), moved - xy, atol=1e-9)


def test_rigid_flow_checks_shapes_and_types():
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        rigid_flow_cells(np.eye(3), np.zeros(2), SPEC)
    with pytest.raises(ValueError, match=r"\(2, 2\).*\(3,\)"):
        rigid_flow_cells(np.eye(2), np.zeros(3), SPEC)
    with pytest.raises(TypeError):
        rigid_flow_cells(torch.eye(2), np.zeros(2), SPEC)


def test_ego_flow_of_a_4x4_uses_its_yaw_and_xy():
    T = se3_from_xyz_rpy(1.2, -0.3, 0.05, 0.01, -0.02, np.deg2rad(3.0))
    np.testing.assert_allclose(
        ego_flow_cells(T, SPEC),
        rigid_flow_cells(_rot(np.deg2rad(3.0)), np.array([1.2, -0.3]), SPEC),
        atol=1e-5,
    )


# -- rasterise_gt --------------------------------------------------------------------------


def _static_scene(rng: np.random.Generator, n_walls: int = 12) -> np.ndarray:
    """Dense points on random vertical walls and a few clusters, lidar-frame x, y within 24 m."""
    parts = []
    for _ in range(n_walls):
        a, b = rng.uniform(-24, 24, 2), rng.uniform(-24, 24, 2)
        s = np.linspace(0, 1, int(np.linalg.norm(b - a) / 0.03) + 2)[:, None]
        parts.append(a + s * (b - a))
    for _ in range(6):
        parts.append(rng.uniform(-24, 24, 2) + rng.normal(0, 0.6, (300, 2)))
    xy = np.concatenate(parts)
    z = rng.uniform(-1.7, 0.5, len(xy))
    return np.concatenate([xy, z[:, None], rng.uniform(0, 1, (len(xy), 1))], 1).astype(np.float32)


def _move(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = points.copy()
    out[:, :2] = (points[:, :2].astype(np.float64) @ R.T + t).astype(np.float32)
    return out


def _occupancy(points: np.ndarray) -> np.ndarray:
    flat, inside = SPEC.xy_to_flat_index(points[:, 0], points[:, 1])
    occ = np.zeros(SPEC.size * SPEC.size, bool)
    occ[flat[inside]] = True
    return occ.reshape(SPEC.shape)


def _warp_match(occ_1, occ_2, flow):
    """Fractions of frame-1 occupied cells whose flow lands (rounded) on an occupied frame-2
    cell: exactly, and within one cell (Chebyshev). Cells warped off the grid are left out."""
    r, c = np.nonzero(occ_1)
    c2 = np.rint(c + flow[0, r, c]).astype(int)
    r2 = np.rint(r + flow[1, r, c]).astype(int)
    keep = (r2 >= 1) & (r2 < SPEC.size - 1) & (c2 >= 1) & (c2 < SPEC.size - 1)
    r2, c2 = r2[keep], c2[keep]
    exact = occ_2[r2, c2]
    near = np.zeros_like(exact)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= occ_2[r2 + dr, c2 + dc]
    return exact.mean(), near.mean()


# Stated tolerance: warping frame t's occupancy by the rigid flow (each occupied cell
# centre moved by its flow and rounded) lands on an occupied frame t+1 cell for ALL occupied
# cells within one cell (Chebyshev), and for >= 55 % exactly. The first is a guarantee: a
# point is at most half a cell diagonal (0.106 m) from its cell centre, so after the motion
# it is within one cell of the warped centre. The second is empirical: the warped centre
# of a cell on a thin (one-cell) wall can fall beside the moved wall; worst for motions of
# half a cell in both axes (5 seeded scenes: 0.62 to 0.68), typically 0.76 to 0.84 (40
# random motions); wrong flows: 0.02 to 0.06 for the fixed motion below.
EXACT_MIN = 0.55


@settings(
    max_examples=15,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    seed=st.integers(0, 2**31 - 1),
    yaw_deg=st.floats(-5.0, 5.0),
    tx=st.floats(-2.5, 2.5),
    ty=st.floats(-2.5, 2.5),
)
def test_rigid_flow_carries_occupancy_of_a_static_scene(seed, yaw_deg, tx, ty):
    # the paper's KITTI maxima: 2.5 m and 5 deg per frame (Section V, reduced field)
    rng = np.random.default_rng(seed)
    pts_1 = _static_scene(rng)
    R, t = _rot(np.deg2rad(yaw_deg)), np.array([tx, ty])
    pts_2 = _move(pts_1, R, t)  # static world: p_2 = T_2_from_1 p_1
    exact, near = _warp_match(_occupancy(pts_1), _occupancy(pts_2), rigid_flow_cells(R, t, SPEC))
    assert near == 1.0
    assert exact >= EXACT_MIN


def test_half_cell_motion_is_the_worst_case_and_still_within_tolerance():
    pts_1 = _static_scene(np.random.default_rng(11))
    t = np.array([0.075, 0.075])
    exact, near = _warp_match(
        _occupancy(pts_1),
        _occupancy(_move(pts_1, np.eye(2), t)),
        rigid_flow_cells(np.eye(2), t, SPEC),
    )
    assert near == 1.0 and exact >= EXACT_MIN


def test_wrong_flows_do_not_carry_occupancy():
    rng = np.random.default_rng(7)
    pts_1 = _static_scene(rng)
    R, t = _rot(np.deg2rad(3.0)), np.array([1.8, -1.1])
    occ_1, occ_2 = _occupancy(pts_1), _occupancy(_move(pts_1, R, t))
    right = rigid_flow_cells(R, t, SPEC)
    assert _warp_match(occ_1, occ_2, right)[0] >= 0.7
    # swapped channels, the sign, the inverse motion, no motion
    for wrong in (right[::-1], -right, rigid_flow_cells(R.T, -R.T @ t, SPEC), np.zeros_like(right)):
        exact, near = _warp_match(occ_1, occ_2, wrong)
        assert exact < 0.2 and near < 0.5


def _gt_frame(points, next_points, instance_id, velocity, T_world_from_lidar=np.eye(4), index=0):
    gt = FrameGT(instance_id=instance_id, velocity_world=velocity, points_next_lidar=next_points)
    return Frame(index=index, points_lidar=points, T_world_from_lidar=T_world_from_lidar, gt=gt)


def test_rasterise_gt_static_world_and_one_moving_car():
    rng = np.random.default_rng(3)
    static = _static_scene(rng, n_walls=6)
    car = np.concatenate(
        [
            rng.uniform([8, 3], [12, 5], (400, 2)),
            rng.uniform(-1.5, 0, (400, 1)),
            np.full((400, 1), 0.5),
        ],
        1,
    )
    pts = np.concatenate([static, car]).astype(np.float32)
    n_s = len(static)
    T_w_1 = np.eye(4)
    T_w_2 = se3_from_xyz_rpy(1.0, 0.1, 0.0, 0.0, 0.0, np.deg2rad(1.0))  # ego drives 1 m
    T_2_from_1 = np.linalg.inv(T_w_2) @ T_w_1
    R, t = T_2_from_1[:2, :2], T_2_from_1[:2, 3]
    nxt = np.empty((len(pts), 3), np.float32)
    nxt[:, :2] = pts[:, :2] @ R.T + t
    nxt[n_s:, 0] += 0.8  # the car drives 0.8 m further along x (8 m/s)
    nxt[:, 2] = pts[:, 2]
    ids = np.r_[np.zeros(n_s), np.ones(len(car))].astype(np.int32)
    vel = np.zeros((len(pts), 3), np.float32)
    vel[n_s:, 0] = 8.0
    frame_1 = _gt_frame(pts, nxt, ids, vel, T_w_1, 0)
    frame_2 = Frame(index=1, points_lidar=pts, T_world_from_lidar=T_w_2)
    gt = rasterise_gt(frame_1, frame_2, SPEC)

    assert gt.flow.shape == (2, 400, 400) and gt.flow.dtype == np.float32
    occ = _occupancy(pts)
    np.testing.assert_array_equal(gt.valid, occ.astype(np.float32))
    car_cells = _occupancy(car.astype(np.float32))
    static_cells = _occupancy(static) & ~car_cells
    assert np.all(gt.moving_mask[car_cells] == 0)
    assert np.all(gt.moving_mask[static_cells] == 1)
    assert np.all(gt.moving_mask[~occ] == 1)
    # static cells: the rigid ego flow, to within the spread of points in a cell
    np.testing.assert_allclose(gt.T_2_from_1, T_2_from_1, atol=1e-12)
    ego = gt.ego_flow
    np.testing.assert_allclose(gt.flow[:, static_cells], ego[:, static_cells], atol=0.02)
    # car cells: ego flow plus 0.8 m along x = 5.33 cells up
    np.testing.assert_allclose(gt.flow[1, car_cells] - ego[1, car_cells], -0.8 / 0.15, atol=0.02)
    np.testing.assert_allclose(gt.flow[0, car_cells] - ego[0, car_cells], 0.0, atol=0.02)
    assert not gt.flow[:, ~occ].any()


def test_majority_vote_threshold_and_unknown_next_positions():
    base = SPEC.colrow_to_xy(np.array([[100.0, 100.0], [300.0, 50.0]]))
    pts = np.array(
        [[*base[0], -1.0, 0.1]] * 3 + [[*base[1], -1.0, 0.1]] * 2 + [[*base[1] + 0.01, -1.0, 0.1]],
        np.float32,
    )
    nxt = pts[:, :3].copy()
    nxt[5] = np.nan  # the last point has no known next position
    ids = np.array([1, 1, 0, 2, 0, 2], np.int32)
    vel = np.zeros((6, 3), np.float32)
    vel[[0, 1], 0] = 1.0  # cell A: 2 of 3 moving
    vel[3, 1] = 0.2  # cell B: one agent point, below 0.3 m/s; the other unknown
    gt = rasterise_gt(_gt_frame(pts, nxt, ids, vel), None, SPEC)
    assert gt.moving_mask[100, 100] == 0.0
    assert gt.moving_mask[50, 300] == 1.0
    assert gt.valid[50, 300] == 1.0 and gt.valid.sum() == 2
    assert gt.T_2_from_1 is None and gt.ego_flow is None
    strict = rasterise_gt(
        _gt_frame(pts, nxt, ids, vel), None, SPEC, config=GTConfig(moving_speed_mps=2.0)
    )
    assert strict.moving_mask[100, 100] == 1.0


def test_rasterise_gt_needs_ground_truth_of_matching_shape():
    pts = np.zeros((4, 4), np.float32)
    with pytest.raises(ValueError, match="no ground truth"):
        rasterise_gt(Frame(index=3, points_lidar=pts, T_world_from_lidar=np.eye(4)), None, SPEC)
    bad = _gt_frame(
        pts, np.zeros((3, 3), np.float32), np.zeros(4, np.int32), np.zeros((4, 3), np.float32)
    )
    with pytest.raises(ValueError, match=r"points_next_lidar has shape \(3, 3\)"):
        rasterise_gt(bad, None, SPEC)
