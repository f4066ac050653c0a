"""A moving cluster registered on its own (flowcore/teacher/register.py) and the teacher's
``mover_flow: search``: shifts found that a person can check on a drawn pair, the ambiguity
of an object sliding along itself, and the car that drives with the ego, which the classical
flow calls static."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.teacher.flow import TeacherConfig, teacher_flow
from flowcore.teacher.register import register_cluster

pytestmark = pytest.mark.numerics


def _car(h: int = 6, w: int = 12) -> np.ndarray:
    """A car's max heights: a sloping bonnet, a roof and a boot (u8)."""
    car = np.full((h, w), 90, np.uint8)
    car[:, 3:9] = 140
    car[:, :2] = 60
    car[0], car[-1] = 70, 70
    return car


def _place(img: np.ndarray, obj: np.ndarray, r: int, c: int) -> None:
    img[r : r + obj.shape[0], c : c + obj.shape[1]] = obj


@pytest.mark.parametrize("shift", [(5, -3), (-8, 0), (0, 0), (11, 7)])
def test_a_cluster_is_found_at_its_true_shift(shift):
    a, b = np.zeros((80, 80), np.uint8), np.zeros((80, 80), np.uint8)
    _place(a, _car(), 30, 30)
    _place(b, _car(), 30 + shift[1], 30 + shift[0])
    rows, cols = np.nonzero(a)
    fit = register_cluster(a, b, rows, cols, np.zeros((2, len(rows))), radius=12, tol_u8=12.0)
    np.testing.assert_allclose(fit.shift, shift, atol=0.1)  # sub-cell parabola: asymmetric costs
    assert fit.cost == 0 and fit.agree == 1 and not fit.ambiguous
    if shift != (0, 0):
        assert fit.cost_ego > 30  # the ego motion alone lands much of the car on the road


def test_the_search_is_relative_to_the_ego_flow():
    """Every cell moved 7 columns by the ego motion; a car that keeps its place on the grid
    (it drives with the ego) is found 7 columns back from where the ego motion lands it."""
    a, b = np.zeros((80, 80), np.uint8), np.zeros((80, 80), np.uint8)
    _place(a, _car(), 30, 30)
    _place(b, _car(), 30, 30)
    rows, cols = np.nonzero(a)
    ego = np.stack([np.full(len(rows), 7.0), np.zeros(len(rows))])
    fit = register_cluster(a, b, rows, cols, ego, radius=12, tol_u8=12.0)
    np.testing.assert_allclose(fit.shift, (-7, 0), atol=0.1)


def test_a_uniform_strip_sliding_along_itself_is_ambiguous():
    a, b = np.zeros((80, 80), np.uint8), np.zeros((80, 80), np.uint8)
    a[40:42, 5:75] = 150
    b[40:42, 5:75] = 150
    rows, cols = np.nonzero(a[:, 30:50])
    cols = cols + 30
    fit = register_cluster(a, b, rows, cols, np.zeros((2, len(rows))), radius=6, tol_u8=12.0)
    assert fit.ambiguous


def test_register_cluster_refuses_an_empty_cluster():
    a = np.zeros((8, 8), np.uint8)
    with pytest.raises(ValueError):
        register_cluster(a, a, np.array([], np.int64), np.array([], np.int64),
                         np.zeros((2, 0)), radius=2, tol_u8=1.0)  # fmt: skip


def _street(ego_cols: int):
    """Two height images of a street: walls with pillars (textured, so the ego motion is
    seen) moved ``ego_cols`` by the ego motion, and a car that keeps its place (it drives
    with the ego at the same speed). Returns (a, b, ego flow (2, H, W), car mask)."""
    a, b = np.zeros((96, 96), np.uint8), np.zeros((96, 96), np.uint8)
    for img, off in ((a, 0), (b, ego_cols)):
        img[8:10, 4 + off : 90 + off] = 180
        for c in range(6, 88, 9):
            img[10:13, c + off : c + off + 2] = 220
    _place(a, _car(), 50, 40)
    _place(b, _car(), 50, 40)
    ego = np.zeros((2, 96, 96), np.float32)
    ego[0] = ego_cols
    car = np.zeros((96, 96), bool)
    car[50:56, 40:52] = True
    return a, b, ego, car


def test_search_labels_the_car_that_drives_with_the_ego():
    """The classical flow follows the background (the ego flow everywhere, as DIS does on
    such a car): with ``mover_flow: dis`` the car gets no moving label; registered on its
    own, it gets its true zero flow on the grid, and the walls keep the ego flow."""
    a, b, ego, car = _street(6)
    dis_fw, dis_bw = ego.copy(), -ego
    base = teacher_flow(a, b, ego, dis_fw, dis_bw, TeacherConfig())
    assert not base.moving[car].any()
    cfg = TeacherConfig(mover_flow="search", claim_objects=True, grow_cells=3, min_cluster_cells=4)
    lab = teacher_flow(a, b, ego, dis_fw, dis_bw, cfg)
    assert lab.n_movers == 1 and lab.moving[car].all()
    np.testing.assert_allclose(lab.flow[:, car], 0.0, atol=0.1)
    assert lab.confidence[car].min() > 0.9
    walls = a > 150
    assert not lab.moving[walls].any()
    np.testing.assert_allclose(lab.flow[:, walls], ego[:, walls])


def test_search_leaves_a_still_scene_static():
    a, b, ego, car = _street(0)
    cfg = TeacherConfig(mover_flow="search", claim_objects=True, grow_cells=3, min_cluster_cells=4)
    lab = teacher_flow(a, b, ego, ego.copy(), -ego, cfg)
    assert lab.n_movers == 0 and (lab.flow == 0).all()


@pytest.mark.parametrize(
    "bad",
    [{"mover_flow": "icp"}, {"search_radius_cells": 0}, {"search_radius_cells": 2.5},
     {"search_margin": 0.0}, {"search_margin": 1.5}],
)  # fmt: skip
def test_search_settings_are_checked(bad):
    with pytest.raises(ValueError):
        TeacherConfig(**bad)
