"""Box propagation by flow, its baselines and the tracking IoU."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import se3_from_xyz_rpy, yaw_of
from flowcore.eval.propagation import (
    box_footprint_cells,
    ego_motion_flow_cells,
    mean_flow_in_boxes,
    propagate_boxes,
    tracking_iou,
    zero_flow_cells,
)
from flowcore.frame import Boxes
from flowcore.grid.spec import GridSpec

SPEC = GridSpec(extent_m=30.0, cell_m=0.15)  # 200 x 200: small and fast


def boxes(rows, ids=None, cls=None) -> Boxes:
    """rows of x, y, l, w, yaw -> Boxes (z 0, height 1.5)."""
    r = np.asarray(rows, dtype=np.float64).reshape(-1, 5)
    k = len(r)
    return Boxes(
        np.c_[r[:, :2], np.zeros(k)],
        np.c_[r[:, 2:4], np.full(k, 1.5)],
        r[:, 4],
        np.arange(k, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64),
        np.array(["Car"] * k if cls is None else cls, dtype=object),
    )


def constant_flow(d_col: float, d_row: float) -> np.ndarray:
    flow = np.zeros((2, *SPEC.shape))
    flow[0], flow[1] = d_col, d_row
    return flow


def test_footprint_cells_counted_by_hand():
    # 0.9 x 0.6 box at the sensor: cell centres sit at +-0.075, +-0.225, ... so |x| <= 0.45
    # holds for 6 centres and |y| <= 0.3 for 4: 24 cells
    rows, cols = box_footprint_cells(np.zeros(2), 0.9, 0.6, 0.0, SPEC)
    assert len(rows) == 24
    assert sorted(set(rows.tolist())) == list(range(97, 103))
    assert sorted(set(cols.tolist())) == list(range(98, 102))
    # the same box turned 90 deg swaps the extents
    rows, cols = box_footprint_cells(np.zeros(2), 0.9, 0.6, np.pi / 2, SPEC)
    assert len(set(rows.tolist())) == 4 and len(set(cols.tolist())) == 6
    # outside the grid: no cells
    assert len(box_footprint_cells(np.array([100.0, 0.0]), 4, 2, 0.0, SPEC)[0]) == 0


def test_constant_flow_moves_boxes_by_that_flow_in_metres():
    b = boxes([[5, 2, 4, 2, 0.3], [-8, -6, 1, 0.6, -1.0]])
    occ = np.ones(SPEC.shape)
    # +2 columns = 0.3 m towards -y, -4 rows = 0.6 m towards +x (GridSpec conventions)
    moved = propagate_boxes(b, constant_flow(2.0, -4.0), occ, SPEC)
    np.testing.assert_allclose(
        moved.centre_lidar[:, :2], b.centre_lidar[:, :2] + [0.6, -0.3], atol=1e-12
    )
    np.testing.assert_array_equal(moved.centre_lidar[:, 2], b.centre_lidar[:, 2])
    np.testing.assert_array_equal(moved.yaw_rad, b.yaw_rad)
    np.testing.assert_array_equal(moved.size_lwh, b.size_lwh)
    np.testing.assert_array_equal(moved.track_id, b.track_id)


def test_only_occupied_cells_count_with_footprint_fallback():
    b = boxes([[5, 0, 4, 2, 0], [-5, 0, 4, 2, 0]])
    flow = constant_flow(0.0, 0.0)
    occ = np.zeros(SPEC.shape)
    r, c = box_footprint_cells(np.array([5.0, 0.0]), 4, 2, 0.0, SPEC)
    occ[r[:10], c[:10]] = 1  # ten occupied cells of box 0 move 1 row up (+0.15 m in x)
    flow[1, r[:10], c[:10]] = -1.0
    flow[0] = np.where(occ > 0, 0.0, 3.0)  # elsewhere everything slides 3 columns
    bf = mean_flow_in_boxes(
        b, np.stack([-flow[1] * SPEC.cell_m, -flow[0] * SPEC.cell_m]), occ, SPEC
    )
    np.testing.assert_allclose(bf.mean_m, [[0.15, 0.0], [0.0, -0.45]], atol=1e-12)
    assert bf.n_cells[0] == 10 and bf.from_occupied.tolist() == [True, False]
    assert bf.n_cells[1] == len(box_footprint_cells(np.array([-5.0, 0.0]), 4, 2, 0.0, SPEC)[0])
    moved = propagate_boxes(b, flow, occ, SPEC)
    np.testing.assert_allclose(moved.centre_lidar[:, :2], [[5.15, 0], [-5, -0.45]], atol=1e-12)


def test_ground_returns_inside_a_footprint_do_not_move_the_box():
    # a car drives 4 rows (+0.6 m in x); its 12 tall cells carry that flow, the 30 road
    # returns around it inside the same footprint carry the road's (zero) flow
    b = boxes([[5, 0, 4, 2, 0], [-5, 0, 4, 2, 0]])
    occ, height, flow = np.zeros(SPEC.shape), np.zeros(SPEC.shape), constant_flow(0.0, 0.0)
    r, c = box_footprint_cells(np.array([5.0, 0.0]), 4, 2, 0.0, SPEC)
    occ[r[:42], c[:42]] = 1
    height[r[:12], c[:12]] = 1.4
    flow[1, r[:12], c[:12]] = -4.0
    r2, c2 = box_footprint_cells(np.array([-5.0, 0.0]), 4, 2, 0.0, SPEC)
    occ[r2[:5], c2[:5]] = 1  # box 1: road returns only (low), flow 1 column
    flow[0, r2[:5], c2[:5]] = 1.0
    moved = propagate_boxes(b, flow, occ, SPEC, max_height_1_m=height)
    # the object's cells alone: the full 0.6 m; box 1 falls back to its occupied cells
    np.testing.assert_allclose(moved.centre_lidar[:, :2], [[5.6, 0], [-5, -0.15]], atol=1e-12)
    bf = mean_flow_in_boxes(b, np.zeros((2, *SPEC.shape)), occ, SPEC, max_height_m=height)
    assert bf.n_cells.tolist() == [12, 5]
    assert bf.from_object.tolist() == [True, False] and bf.from_occupied.tolist() == [True, True]
    # without the height layer the road's returns dilute the car's motion: 12/42 of 0.6 m
    diluted = propagate_boxes(b, flow, occ, SPEC)
    assert diluted.centre_lidar[0, 0] == pytest.approx(5.0 + 0.6 * 12 / 42)
    with pytest.raises(ValueError, match="max height"):
        mean_flow_in_boxes(b, np.zeros((2, *SPEC.shape)), occ, SPEC, max_height_m=height[:5])


def test_box_outside_the_grid_stays_and_yaw_delta_turns():
    b = boxes([[100, 0, 4, 2, 0.1], [0, 0, 4, 2, 0.1]])
    moved = propagate_boxes(
        b, constant_flow(1.0, 1.0), np.ones(SPEC.shape), SPEC, yaw_delta_rad=0.25
    )
    np.testing.assert_allclose(moved.centre_lidar[0], b.centre_lidar[0])
    np.testing.assert_allclose(moved.yaw_rad, [0.35, 0.35])


def test_zero_flow_baseline_leaves_boxes():
    b = boxes([[5, 2, 4, 2, 0.3]])
    moved = propagate_boxes(b, zero_flow_cells(SPEC), np.ones(SPEC.shape), SPEC)
    np.testing.assert_array_equal(moved.centre_lidar, b.centre_lidar)


def test_ego_motion_baseline_equals_transforming_the_box():
    # The ego drives 1.2 m forward and turns 3 deg; static boxes move by T_2_from_1.
    T_2_from_1 = np.linalg.inv(se3_from_xyz_rpy(1.2, 0.1, 0, 0, 0, np.radians(3)))
    # centre on a cell corner (multiples of 0.15 m): the footprint's cells are point-symmetric
    # about it, so the mean of the affine flow is the flow at the centre
    b = boxes([[10.05, -4.95, 4, 2, 0.4]])
    moved = propagate_boxes(
        b,
        ego_motion_flow_cells(T_2_from_1, SPEC),
        np.ones(SPEC.shape),
        SPEC,
        yaw_delta_rad=yaw_of(T_2_from_1),
    )
    expected = T_2_from_1 @ np.r_[b.centre_lidar[0], 1.0]
    np.testing.assert_allclose(moved.centre_lidar[0, :2], expected[:2], atol=1e-9)
    assert moved.yaw_rad[0] == pytest.approx(0.4 - np.radians(3))


def test_tracking_iou_matches_by_track_id():
    frame_2 = boxes(
        [[0, 0, 4, 2, 0], [10, 0, 4, 2, 0], [20, 0, 4, 2, 0], [0, 9, 4, 2, 0]],
        ids=[7, 3, -1, 5],
        cls=["Car", "Car", "DontCare", "Van"],
    )
    pred = boxes(
        [[10, 0, 4, 2, 0], [2, 0, 4, 2, 0], [20, 0, 4, 2, 0], [50, 50, 4, 2, 0], [0, 9, 4, 2, 0]],
        ids=[3, 7, -1, 9, 5],
        cls=["Car", "Car", "DontCare", "Car", "Van"],
    )
    mean, ious = tracking_iou(pred, frame_2)
    # track 3 exact (1), track 7 shifted by half its length (1/3), track 5 exact (1);
    # DontCare and track 9 (absent in frame 2) are not scored
    np.testing.assert_allclose(ious, [1.0, 1 / 3, np.nan, np.nan, 1.0])
    assert mean == pytest.approx((1 + 1 / 3 + 1) / 3)
    mean_cars, ious_cars = tracking_iou(pred, frame_2, classes=("Car",))
    assert mean_cars == pytest.approx(2 / 3) and np.isnan(ious_cars[4])
    assert tracking_iou(pred.select(np.array([3])), frame_2) == (
        None,
        pytest.approx(np.array([np.nan]), nan_ok=True),
    )
    with pytest.raises(ValueError, match="more than once"):
        tracking_iou(boxes([[0, 0, 4, 2, 0]] * 2, ids=[1, 1]), frame_2)


def test_propagated_by_true_flow_scores_one_and_zero_baseline_a_third():
    b1 = boxes([[5, 2, 4, 2, 0]], ids=[4])
    b2 = boxes([[7, 2, 4, 2, 0]], ids=[4])  # the car drove 2 m forward (+x = -rows)
    flow = constant_flow(0.0, -2.0 / SPEC.cell_m)
    occ = np.ones(SPEC.shape)
    assert tracking_iou(propagate_boxes(b1, flow, occ, SPEC), b2)[0] == pytest.approx(1.0)
    assert tracking_iou(propagate_boxes(b1, zero_flow_cells(SPEC), occ, SPEC), b2)[
        0
    ] == pytest.approx(1 / 3)


def test_shape_checks():
    with pytest.raises(ValueError, match=r"\(2,200,200\)"):
        propagate_boxes(boxes([[0, 0, 4, 2, 0]]), np.zeros((2, 10, 10)), np.ones(SPEC.shape), SPEC)
