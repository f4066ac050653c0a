"""Rotated BEV IoU on boxes whose overlaps are worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.errors import DegenerateInputError
from flowcore.eval.box_iou import bev_iou, bev_iou_pairs, box_corners_bev
from flowcore.frame import Boxes


def corners(x, y, l, w, yaw):  # noqa: E741
    return box_corners_bev([[x, y]], l, w, yaw)


def iou(a, b) -> float:
    return float(bev_iou_pairs(corners(*a), corners(*b))[0])


def test_corners_of_a_box_turned_to_face_left():
    # l = 4 along the heading (now +y), w = 2 across it
    c = box_corners_bev([[10.0, 0.0]], 4.0, 2.0, np.pi / 2)[0]
    np.testing.assert_allclose(c, [[9, 2], [9, -2], [11, -2], [11, 2]], atol=1e-12)


def test_identical_boxes_give_one_and_disjoint_boxes_zero():
    box = (3.0, -1.0, 4.0, 2.0, 0.3)
    assert iou(box, box) == pytest.approx(1.0)
    assert iou(box, (30.0, -1.0, 4.0, 2.0, 0.3)) == 0.0


def test_box_and_its_copy_rotated_by_90_degrees():
    # l=4, w=2 crossing at the centre: intersection 2 x 2 = 4, union 8 + 8 - 4 = 12
    assert iou((0, 0, 4, 2, 0), (0, 0, 4, 2, np.pi / 2)) == pytest.approx(1 / 3)


def test_box_shifted_by_half_its_length():
    # overlap 2 x 2 = 4 of two 8 m^2 boxes -> 4 / 12
    assert iou((0, 0, 4, 2, 0), (2, 0, 4, 2, 0)) == pytest.approx(1 / 3)


def test_square_and_its_copy_turned_45_degrees():
    # the overlap of a square of side a with its 45-degree turn is a regular octagon of area
    # 2 a^2 (sqrt 2 - 1); IoU = (sqrt 2 - 1) / (1 - (sqrt 2 - 1)) = 1 / sqrt 2
    assert iou((1, 1, 2, 2, 0), (1, 1, 2, 2, np.pi / 4)) == pytest.approx(1 / np.sqrt(2))


def test_iou_is_invariant_to_moving_both_boxes_rigidly():
    rng = np.random.default_rng(0)
    a = box_corners_bev(
        rng.normal(size=(20, 2)),
        rng.uniform(1, 5, 20),
        rng.uniform(1, 3, 20),
        rng.uniform(-3, 3, 20),
    )
    b = a + rng.normal(scale=0.7, size=(20, 1, 2))
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    before = bev_iou_pairs(a, b)
    after = bev_iou_pairs(a @ R.T + [5, -3], b @ R.T + [5, -3])
    assert (before > 0).sum() > 5  # the case is not all-disjoint
    np.testing.assert_allclose(after, before, atol=1e-12)


def test_bev_iou_of_boxes_ignores_height():
    a = Boxes(
        np.array([[0.0, 0, 0], [0, 0, 0]]),
        np.array([[4.0, 2, 1.5], [4, 2, 1.5]]),
        np.zeros(2),
        np.arange(2),
        np.array(["Car"] * 2, dtype=object),
    )
    b = Boxes(
        np.array([[0.0, 0, 3], [2, 0, 0]]),
        np.array([[4.0, 2, 9], [4, 2, 1.5]]),
        np.zeros(2),
        np.arange(2),
        np.array(["Car"] * 2, dtype=object),
    )
    np.testing.assert_allclose(bev_iou(a, b), [1.0, 1 / 3])


def test_degenerate_and_mismatched_boxes():
    with pytest.raises(DegenerateInputError):
        bev_iou_pairs(corners(0, 0, 0, 2, 0), corners(0, 0, 4, 2, 0))
    with pytest.raises(ValueError, match=r"\(1, 4, 2\) and \(2, 4, 2\)"):
        bev_iou_pairs(corners(0, 0, 4, 2, 0), np.zeros((2, 4, 2)))
    assert bev_iou_pairs(np.zeros((0, 4, 2)), np.zeros((0, 4, 2))).shape == (0,)
