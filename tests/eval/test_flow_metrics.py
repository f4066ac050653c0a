"""End-point error, outliers and moving-region IoU on hand-made fields."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.eval.flow_metrics import endpoint_error_cells, flow_errors, moving_iou

CELL_M = 0.15


def fields(h=4, w=5):
    gt = np.random.default_rng(0).normal(size=(2, h, w))
    valid = np.ones((h, w))
    static = np.ones((h, w))
    return gt, valid, static


def test_ground_truth_against_itself_has_zero_error():
    gt, valid, static = fields()
    static[0, :2] = 0
    e = flow_errors(gt, gt.copy(), valid, static, cell_m=CELL_M)
    assert e.epe_static_m == 0.0 and e.epe_moving_m == 0.0 and e.epe_all_m == 0.0
    assert e.outlier_pct == 0.0
    assert (e.n_static, e.n_moving) == (18, 2)


def test_static_and_moving_errors_by_hand():
    gt = np.zeros((2, 2, 2))
    gt[1, 0, :] = -5.0  # the top row is a car moving 5 rows = 0.75 m forward
    static = np.array([[0.0, 0.0], [1.0, 1.0]])
    valid = np.ones((2, 2))
    pred = gt.copy()
    pred[0, 1, :] = 1.0  # static cells off by one column: 0.15 m
    pred[1, 0, :] = -2.0  # the car's cells off by 3 rows: 0.45 m
    e = flow_errors(pred, gt, valid, static, cell_m=CELL_M)
    assert e.epe_static_m == pytest.approx(0.15) and e.epe_static_cells == pytest.approx(1.0)
    assert e.epe_moving_m == pytest.approx(0.45) and e.epe_moving_cells == pytest.approx(3.0)
    assert e.epe_all_m == pytest.approx(0.3)
    # 0.45 m > 0.3 m and > 5 % of 0.75 m on the car; 0.15 m is below 0.3 m: 2 of 4 cells
    assert e.outlier_pct == pytest.approx(50.0)
    assert set(e.as_dict()) >= {"epe_static_m", "epe_moving_m", "outlier_pct"}


def test_outlier_needs_both_the_absolute_and_the_relative_excess():
    gt = np.zeros((2, 1, 1))
    gt[1] = -100.0  # 15 m of motion
    pred = gt + np.array([0.0, 4.0]).reshape(2, 1, 1)  # 0.6 m off: > 0.3 m but < 5 % of 15 m
    assert (
        flow_errors(pred, gt, np.ones((1, 1)), np.zeros((1, 1)), cell_m=CELL_M).outlier_pct == 0.0
    )


def test_invalid_cells_are_ignored_and_empty_sets_are_none():
    gt, valid, static = fields()
    pred = gt.copy()
    valid[2:] = 0
    pred[:, 2:] += 1000.0
    e = flow_errors(pred, gt, valid, static, cell_m=CELL_M)
    assert e.epe_static_m == 0.0 and e.epe_moving_m is None and e.n_moving == 0
    none_valid = flow_errors(pred, gt, np.zeros_like(valid), static, cell_m=CELL_M)
    assert none_valid.epe_all_m is None and none_valid.outlier_pct is None


def test_endpoint_error_cells_and_shape_checks():
    a = np.zeros((2, 1, 2))
    b = np.zeros((2, 1, 2))
    b[:, 0, 1] = (3.0, 4.0)
    np.testing.assert_allclose(endpoint_error_cells(a, b), [[0.0, 5.0]])
    with pytest.raises(ValueError, match=r"\(2, 1, 2\) and \(2, 2, 2\)"):
        endpoint_error_cells(a, np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="masks"):
        flow_errors(a, b, np.ones((3, 3)), np.ones((1, 2)), cell_m=CELL_M)


def test_moving_iou_by_hand():
    gt = np.array([[0, 0, 1, 1], [1, 1, 1, 1.0]])  # 0 = moving
    pred = np.array([[0.2, 0.9, 0.4, 1], [1, 1, 1, 1.0]])  # < 0.5 = moving: cells 0 and 2
    valid = np.ones_like(gt)
    # intersection {0}, union {0, 1, 2}
    assert moving_iou(pred, gt, valid) == pytest.approx(1 / 3)
    assert moving_iou(gt, gt, valid) == 1.0
    valid[0, 2] = 0  # the false positive lies outside the GT's valid cells
    assert moving_iou(pred, gt, valid) == pytest.approx(1 / 2)
    assert moving_iou(np.ones_like(gt), np.ones_like(gt), valid) is None
    assert moving_iou(1 - gt, gt, valid) == 0.0
