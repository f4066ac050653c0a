"""Recursive extraction on hand-built flow fields: known SE(2) motions come out exactly."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.errors import DegenerateInputError
from flowcore.extract import ExtractConfig, extract_motions, levels_to_rgb
from flowcore.extract.render import LEVEL_0_RGB, level_rgb
from flowcore.grid.gt import rigid_flow_cells
from flowcore.grid.spec import GridSpec

SPEC = GridSpec(extent_m=19.2, cell_m=0.15)  # 128 x 128
N = SPEC.size


def _rot(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


EGO = (_rot(1.5), np.array([-1.2, 0.1]))  # ego drives ~1.2 m forward, turning left
CAR = (_rot(-4.0), np.array([-2.5, 0.4]))  # oncoming, turning
BIKE = (_rot(2.0), np.array([-0.3, 0.9]))  # crossing


def _box(r0, r1, c0, c1) -> np.ndarray:
    m = np.zeros((N, N), bool)
    m[r0:r1, c0:c1] = True
    return m


def _scene(movers, *, fill: float = 0.5, seed: int = 0):
    """Flow (2, H, W) float64 of EGO everywhere and each (motion, mask) of ``movers`` on its
    mask; weights = a random occupancy with ``fill`` of the cells."""
    flow = rigid_flow_cells(*EGO, SPEC)
    for (R, t), mask in movers:
        flow[:, mask] = rigid_flow_cells(R, t, SPEC)[:, mask]
    w = (np.random.default_rng(seed).random((N, N)) < fill).astype(np.float64)
    return flow, w


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _assert_motion(level, motion, *, atol=1e-9):
    np.testing.assert_allclose(level.R, motion[0], atol=atol)
    np.testing.assert_allclose(level.t_m, motion[1], atol=atol)


def test_ego_and_two_rigid_movers_are_recovered_exactly():
    car, bike = _box(20, 50, 30, 45), _box(80, 95, 90, 120)
    flow, w = _scene([(CAR, car), (BIKE, bike)])
    ex = extract_motions(flow, w, SPEC, depth=3)
    assert len(ex) == 3 and not ex.stopped_early and ex.stop_reason is None
    occ = w > 0
    _assert_motion(ex[0], EGO)
    assert _iou(ex[0].mask, occ & ~car & ~bike) > 0.99
    assert ex[0].yaw_deg == pytest.approx(1.5, abs=1e-9)
    # levels 1 and 2 in either order: each is one mover
    by_iou = {
        name: max(ex[1:], key=lambda lv, m=m: _iou(lv.mask, occ & m))
        for name, m in (("car", car), ("bike", bike))
    }
    assert by_iou["car"] is not by_iou["bike"]
    _assert_motion(by_iou["car"], CAR)
    _assert_motion(by_iou["bike"], BIKE)
    assert _iou(by_iou["car"].mask, occ & car) > 0.9
    assert _iou(by_iou["bike"].mask, occ & bike) > 0.9
    for lv in ex:
        assert lv.n_cells == lv.mask.sum() and lv.mean_residual_cells < 1e-9
    assert ex.n_unexplained_cells == 0
    assert ex.n_weighted_cells == occ.sum()
    assert (ex.level_map() >= 0).sum() == sum(lv.n_cells for lv in ex)  # disjoint masks


def test_float32_flow_keeps_sub_millimetre_accuracy():
    car = _box(20, 50, 30, 45)
    flow, w = _scene([(CAR, car)])
    ex = extract_motions(flow.astype(np.float32), w, SPEC, depth=2)
    _assert_motion(ex[0], EGO, atol=1e-4)
    _assert_motion(ex[1], CAR, atol=1e-4)


def test_frame_convention_forward_drive_is_negative_x_translation():
    """Driving 1 m forward (+x): static content comes 1 m closer, p2 = p1 - (1, 0); in the
    grid that is +6.67 rows (rows run along -x), and level 0 is that T_2_from_1."""
    flow = np.zeros((2, N, N))
    flow[1] = 1.0 / SPEC.cell_m
    ex = extract_motions(flow, np.ones((N, N)), SPEC, depth=1)
    np.testing.assert_allclose(ex[0].t_m, [-1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(ex[0].R, np.eye(2), atol=1e-12)
    assert ex[0].mask.all()


def test_depth_caps_the_levels_and_the_largest_mover_comes_first():
    car, bike = _box(20, 50, 30, 45), _box(80, 95, 90, 120)  # car: 450 cells, bike 450
    big = _box(100, 126, 5, 40)  # 910 cells
    flow, w = _scene([(CAR, car), (BIKE, bike), ((_rot(0.0), np.array([0.5, 0.5])), big)])
    ex = extract_motions(flow, w, SPEC, depth=2)
    assert len(ex) == 2 and ex.stop_reason is None
    np.testing.assert_allclose(ex[1].t_m, [0.5, 0.5], atol=1e-9)
    assert ex.n_unexplained_cells == (w > 0)[car | bike].sum()


def test_ego_motion_wins_even_when_a_mover_covers_a_third_of_the_cells():
    truck = _box(0, 128, 0, 45)  # 35 % of the grid, one side
    flow, w = _scene([(CAR, truck)])
    ex = extract_motions(flow, w, SPEC, depth=2)
    _assert_motion(ex[0], EGO)
    _assert_motion(ex[1], CAR)


def test_no_outliers_gives_one_level_and_says_why():
    flow, w = _scene([])
    ex = extract_motions(flow, w, SPEC, depth=3)
    assert len(ex) == 1 and ex.stopped_early
    assert "stopped after 1 of 3 levels" in ex.stop_reason
    assert "0 outlier cell(s)" in ex.stop_reason
    _assert_motion(ex[0], EGO)


def test_too_few_outliers_stop_early():
    flow, w = _scene([(CAR, _box(20, 22, 30, 32))], fill=1.0)  # 4 cells < min_cells 8
    ex = extract_motions(flow, w, SPEC, depth=2)
    assert len(ex) == 1 and "fewer than min_cells=8" in ex.stop_reason
    assert ex.n_unexplained_cells == 4


def test_all_weights_zero_is_a_clear_error():
    flow, _ = _scene([])
    with pytest.raises(DegenerateInputError, match="no cell has a positive weight"):
        extract_motions(flow, np.zeros((N, N)), SPEC, depth=2)
    # NaN flow everywhere carries no weight either
    with pytest.raises(DegenerateInputError):
        extract_motions(np.full((2, N, N), np.nan), np.ones((N, N)), SPEC, depth=2)


@pytest.mark.parametrize(
    ("flow_shape", "w_shape", "depth", "match"),
    [
        ((2, N, N - 1), (N, N), 2, "flow_cells must be"),
        ((3, N, N), (N, N), 2, "flow_cells must be"),
        ((2, N, N), (N,), 2, "weights must be"),
        ((2, N, N), (N, N), 0, "depth must be"),
    ],
)
def test_bad_shapes_raise_value_error_with_the_shapes(flow_shape, w_shape, depth, match):
    with pytest.raises(ValueError, match=match):
        extract_motions(np.zeros(flow_shape), np.ones(w_shape), SPEC, depth=depth)


def test_negative_weights_are_refused():
    w = np.ones((N, N))
    w[0, 0] = -1
    with pytest.raises(ValueError, match=">= 0"):
        extract_motions(np.zeros((2, N, N)), w, SPEC, depth=1)


def test_a_blended_cell_joins_the_motion_of_its_majority():
    """A cell holding 70 % car points shows 0.7 f_car + 0.3 f_ego: it fits neither motion
    but joins the car; one with 30 % car points stays out of the car's level."""
    car = _box(40, 60, 40, 60)
    flow, w = _scene([(CAR, car)], fill=1.0)
    f_ego, f_car = rigid_flow_cells(*EGO, SPEC), rigid_flow_cells(*CAR, SPEC)
    flow[:, 60, 50] = 0.7 * f_car[:, 60, 50] + 0.3 * f_ego[:, 60, 50]
    flow[:, 61, 50] = 0.3 * f_car[:, 61, 50] + 0.7 * f_ego[:, 61, 50]
    ex = extract_motions(flow, w, SPEC, depth=2)
    assert ex[1].mask[60, 50] and not ex[1].mask[61, 50]
    assert ex[1].n_inliers == car.sum() and ex[1].n_cells == car.sum() + 1
    off = extract_motions(flow, w, SPEC, depth=2, config=ExtractConfig(assign_blends=False))
    assert not off[1].mask[60, 50] and off[1].n_cells == car.sum()


def test_noisy_flow_within_the_threshold_is_still_recovered():
    car = _box(20, 50, 30, 45)
    flow, w = _scene([(CAR, car)])
    flow = flow + np.random.default_rng(1).normal(0.0, 0.05, flow.shape)  # 0.05 cells
    ex = extract_motions(flow, w, SPEC, depth=2)
    _assert_motion(ex[0], EGO, atol=5e-3)
    _assert_motion(ex[1], CAR, atol=2e-2)
    assert _iou(ex[1].mask, car & (w > 0)) > 0.95


def test_metres_threshold_equals_the_same_threshold_in_cells():
    car = _box(20, 50, 30, 45)
    flow, w = _scene([(CAR, car)])
    a = extract_motions(flow, w, SPEC, depth=2, config=ExtractConfig(inlier_threshold=0.5))
    b = extract_motions(
        flow,
        w,
        SPEC,
        depth=2,
        config=ExtractConfig(inlier_threshold=0.075, threshold_unit="metres"),
    )
    assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a, b, strict=True))


def test_relative_motion_of_a_mover_composes_back():
    car = _box(20, 50, 30, 45)
    flow, w = _scene([(CAR, car)])
    ex = extract_motions(flow, w, SPEC, depth=2)
    np.testing.assert_allclose(ex[0].T_2_from_1 @ ex[1].relative_to(ex[0]), ex[1].T_2_from_1)
    np.testing.assert_allclose(ex[0].relative_to(ex[0]), np.eye(3), atol=1e-12)


def test_level_colours_and_map():
    car = _box(20, 50, 30, 45)
    flow, w = _scene([(CAR, car)])
    ex = extract_motions(flow, w, SPEC, depth=2)
    lab = ex.level_map()
    assert lab.shape == (N, N) and set(np.unique(lab)) == {-1, 0, 1}
    rgb = levels_to_rgb(ex)
    assert rgb.shape == (N, N, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[ex[1].mask][0]) == level_rgb(1)
    assert tuple(rgb[ex[0].mask][0]) == LEVEL_0_RGB
    assert not rgb[w == 0].any()  # empty cells are black


@pytest.mark.parametrize(
    "kw",
    [
        {"inlier_threshold": 0.0},
        {"threshold_unit": "feet"},
        {"min_cells": 2},
        {"merge_gap_cells": -1},
    ],
)
def test_bad_config_is_refused(kw):
    with pytest.raises(ValueError):
        ExtractConfig(**kw)
