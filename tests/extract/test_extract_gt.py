"""Per-cell instance ids of the ground truth and the scores of an extraction against it."""

from __future__ import annotations

import numpy as np

from flowcore.conventions import se3_from_xyz_rpy
from flowcore.extract import extract_motions, gt_instance_motions, score_levels
from flowcore.extract.evaluate import score_pair
from flowcore.frame import Frame, FrameGT
from flowcore.grid.gt import rasterise_gt
from flowcore.grid.spec import GridSpec

SPEC = GridSpec(extent_m=19.2, cell_m=0.15)


def _frame(pts, nxt, ids, vel, T=np.eye(4), index=0) -> Frame:
    gt = FrameGT(instance_id=ids, velocity_world=vel, points_next_lidar=nxt)
    return Frame(index=index, points_lidar=pts, T_world_from_lidar=T, gt=gt)


def test_instance_id_is_the_majority_of_the_cells_points():
    base = SPEC.colrow_to_xy(np.array([[10.0, 10.0], [30.0, 50.0], [60.0, 60.0]]))
    pts = np.array(
        [[*base[0], -1.0, 0.1]] * 3 + [[*base[1], -1.0, 0.1]] * 3 + [[*base[2], -1.0, 0.1]],
        np.float32,
    )
    nxt = pts[:, :3].copy()
    nxt[5] = np.nan  # cell B's third point has no known next position: it does not vote
    ids = np.array([4, 4, 0, 2, 0, 2, 7], np.int32)
    gt = rasterise_gt(_frame(pts, nxt, ids, np.zeros((7, 3), np.float32)), None, SPEC)
    assert gt.instance_id.shape == SPEC.shape and gt.instance_id.dtype == np.int32
    assert gt.instance_id[10, 10] == 4
    assert gt.instance_id[50, 30] == 0  # tie 2 vs 0: the smaller id
    assert gt.instance_id[60, 60] == 7
    assert (gt.instance_id == -1).sum() == SPEC.size**2 - 3
    np.testing.assert_array_equal(gt.instance_id >= 0, gt.valid > 0)


def _car_scene(rng):
    """Ego drives 1 m and turns 1 deg; a car (id 3) drives 0.8 m further and turns 3 deg."""
    n_s = 6000
    ground = np.c_[rng.uniform(-9, 9, (n_s, 2)), np.full(n_s, -1.7)]
    car_local = np.c_[
        rng.uniform(-2, 2, 800), rng.uniform(-0.9, 0.9, 800), rng.uniform(-1.5, 0, 800)
    ]
    car = car_local + [5.0, 3.0, 0.0]
    keep = ~((np.abs(ground[:, 0] - 5) < 2.3) & (np.abs(ground[:, 1] - 3) < 1.2))
    ground = ground[keep]
    pts = np.r_[ground, car]
    T_2_from_1 = np.linalg.inv(se3_from_xyz_rpy(1.0, 0.0, 0.0, 0.0, 0.0, np.deg2rad(1.0)))
    T_car = T_2_from_1 @ se3_from_xyz_rpy(5.8, 3.0, 0, 0, 0, np.deg2rad(3.0))
    T_car = T_car @ np.linalg.inv(se3_from_xyz_rpy(5.0, 3.0, 0, 0, 0, 0.0))
    nxt = np.r_[
        ground @ T_2_from_1[:3, :3].T + T_2_from_1[:3, 3], car @ T_car[:3, :3].T + T_car[:3, 3]
    ]
    ids = np.r_[np.zeros(len(ground)), np.full(len(car), 3)].astype(np.int32)
    vel = np.zeros((len(pts), 3), np.float32)
    vel[len(ground) :, 0] = 8.0
    f1 = _frame(
        np.c_[pts, np.full(len(pts), 0.5)].astype(np.float32), nxt.astype(np.float32), ids, vel
    )
    f2 = Frame(index=1, points_lidar=f1.points_lidar, T_world_from_lidar=np.linalg.inv(T_2_from_1))
    return f1, f2, T_2_from_1, T_car


def test_instance_motions_are_the_true_rigid_motions():
    f1, _, _, T_car = _car_scene(np.random.default_rng(0))
    motions = gt_instance_motions(f1)
    assert set(motions) == {3}
    R, t = motions[3]
    np.testing.assert_allclose(R, T_car[:2, :2], atol=1e-5)
    np.testing.assert_allclose(t, T_car[:2, 3], atol=1e-4)


def test_scores_of_an_extraction_of_the_ground_truth_flow():
    f1, f2, T_2_from_1, T_car = _car_scene(np.random.default_rng(0))
    gt = rasterise_gt(f1, f2, SPEC)
    ex = extract_motions(gt.flow, gt.valid, SPEC, depth=3)
    scores = score_levels(ex, gt, SPEC, gt_instance_motions(f1))
    assert [s.index for s in scores] == list(range(len(ex)))
    s0, s1 = scores[0], scores[1]
    assert s0.gt_instance == 0 and s0.gt_iou > 0.95 and s0.gt_moving is False
    assert s0.t_err_m < 1e-3 and s0.yaw_err_deg < 1e-2 and s0.static_fraction > 0.99
    assert s1.gt_instance == 3 and s1.gt_moving and s1.gt_iou > 0.9
    assert s1.t_err_m < 5e-3 and s1.yaw_err_deg < 5e-2 and s1.centroid_err_m < 5e-3
    assert s1.static_fraction < 0.1
    # the convenience wrapper rasterises the same ground truth
    again = score_pair(ex, f1, f2, SPEC)
    assert [a.gt_iou for a in again] == [s.gt_iou for s in scores]
