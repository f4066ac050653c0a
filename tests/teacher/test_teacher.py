"""The label-free teacher (flowcore/teacher): its ego flow under augmentation, its movers
and confidence on a synthetic pair, and its training labels."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.grid.gt import ego_flow_cells
from flowcore.grid.spec import GridSpec
from flowcore.teacher.flow import TeacherConfig, fb_consistent, teacher_flow
from flowcore.teacher.window import augmented_ego_flow
from flowcore.train.distill import relative_transform_colrow

# a trained network's numbers, or float kernels: CI also runs these on an emulated AVX2 CPU
pytestmark = pytest.mark.numerics


def _T(yaw_deg: float, tx: float, ty: float) -> np.ndarray:
    a = np.deg2rad(yaw_deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:2, 3] = tx, ty
    return T


def test_augmented_ego_flow_without_augmentation_is_the_ego_flow():
    spec = GridSpec(extent_m=12.0, cell_m=0.15)
    T = _T(1.5, -1.1, 0.3)
    got = augmented_ego_flow(
        T,
        spec,
        yaw_rad=0.0,
        shift=(0, 0),
        relative_yaw_rad=0.0,
        relative_shift=(0, 0),
        region=(0, 0, spec.size, spec.size),
    )
    np.testing.assert_allclose(got, ego_flow_cells(T, spec), atol=1e-4)


def test_augmented_ego_flow_of_a_still_pair_is_the_augmentations_own_transform():
    """With T = identity only the relative rotation and shift move the content: the same
    affine map the distillation derives independently."""
    spec = GridSpec(extent_m=30.0, cell_m=0.15)
    origin, n = (40, 60), 64
    shift, rel_shift, yaw, rel = (5, -7), (2, 3), np.deg2rad(8.0), np.deg2rad(-1.5)
    got = augmented_ego_flow(
        np.eye(4),
        spec,
        yaw_rad=yaw,
        shift=shift,
        relative_yaw_rad=rel,
        relative_shift=rel_shift,
        region=(origin[0], origin[1], origin[0] + n, origin[1] + n),
    )
    M = relative_transform_colrow(spec, rel, shift, rel_shift, origin)
    rows, cols = np.mgrid[0:n, 0:n].astype(np.float64)
    p = np.stack([cols, rows])
    want = np.einsum("ij,jhw->ihw", M[:, :2], p) + M[:, 2, None, None] - p
    np.testing.assert_allclose(got, want, atol=1e-3)


def _scene(shift_cols: int, *, textured: bool = True):
    """Two (H, W) uint8 height images: a static wall and a car moved by ``shift_cols``
    (its roof's heights vary along it unless ``textured`` is False)."""
    car = np.full((6, 10), 120, np.uint8)
    if textured:
        car += (12 * np.arange(10)).astype(np.uint8)[None]  # a sloping roof
    a = np.zeros((80, 80), np.uint8)
    a[10:12, 5:75] = 200  # wall
    a[40:46, 20:30] = car
    b = np.zeros_like(a)
    b[10:12, 5:75] = 200
    b[40:46, 20 + shift_cols : 30 + shift_cols] = car
    return a, b


def _flows(shift_cols: int, noise: float = 0.0, seed: int = 0):
    """A classical flow stand-in: zero on the wall, the car's shift on the car."""
    fw = np.zeros((2, 80, 80), np.float32)
    fw[0, 40:46, 20:30] = shift_cols
    bw = np.zeros_like(fw)
    bw[0, 40:46, 20 + shift_cols : 30 + shift_cols] = -shift_cols
    rng = np.random.default_rng(seed)
    return fw + noise * rng.standard_normal(fw.shape), bw + noise * rng.standard_normal(bw.shape)


def test_teacher_finds_a_moving_car_and_gives_the_static_world_the_ego_flow():
    a, b = _scene(4)
    fw, bw = _flows(4, noise=0.2)
    lab = teacher_flow(a, b, np.zeros((2, 80, 80), np.float32), fw, bw, TeacherConfig())
    assert lab.n_movers == 1
    car = np.zeros_like(a, bool)
    car[40:46, 20:30] = True
    assert lab.moving[car].all() and not lab.moving[10:12].any()
    # the classical flow on its evidence cells (noise 0.2 cells), one translation elsewhere
    np.testing.assert_allclose(lab.flow[0][car], 4.0, atol=1.0)
    assert abs(np.median(lab.flow[0][car]) - 4.0) < 0.15
    assert (lab.flow[:, 10:12] == 0).all()  # the wall: exactly the (zero) ego flow
    assert (lab.confidence[10:12, 5:75] == 1).all()
    assert lab.confidence[car].min() > 0.5
    assert (lab.confidence[a == 0] == 0).all()


def test_a_mover_claims_the_small_object_it_lies_on():
    """A uniform roof gives the classical flow no evidence where the car overlaps itself:
    without ``claim_objects`` only its leading and trailing cells move; with it, all."""
    a, b = _scene(4, textured=False)
    fw, bw = _flows(4)
    zero = np.zeros((2, 80, 80), np.float32)
    car = np.zeros_like(a, bool)
    car[40:46, 20:30] = True
    part = teacher_flow(a, b, zero, fw, bw, TeacherConfig(claim_objects=False))
    whole = teacher_flow(a, b, zero, fw, bw, TeacherConfig(claim_objects=True))
    assert 0 < part.moving[car].mean() < 1
    assert whole.moving[car].all() and not whole.moving[10:12].any()
    np.testing.assert_allclose(whole.flow[0][car], 4.0, atol=1e-4)


def test_teacher_leaves_a_still_scene_static():
    a, b = _scene(0)
    fw, bw = _flows(0, noise=0.2)
    lab = teacher_flow(a, b, np.zeros((2, 80, 80), np.float32), fw, bw, TeacherConfig())
    assert lab.n_movers == 0 and not lab.moving.any()
    assert (lab.flow == 0).all()


def test_fb_consistency_flags_a_contradicting_backward_flow():
    fw = np.ones((2, 10, 10), np.float32)
    assert fb_consistent(fw, -fw)[2:8, 2:8].all()
    assert not fb_consistent(fw, fw)[2:8, 2:8].any()


@pytest.mark.parametrize(
    "bad", [{"residual_cells": -1}, {"min_cluster_cells": 0}, {"move_cells": float("nan")}]
)
def test_teacher_config_refuses_bad_thresholds(bad):
    with pytest.raises(ValueError):
        TeacherConfig(**bad)


def test_training_with_the_teacher_logs_its_terms_and_follows_its_odometry(tmp_path, monkeypatch):
    """A teacher run on a toy street: the teacher's terms are logged, its odometry is KISS-ICP
    on the scans (close to the street's true 0.8 m, 1 deg per frame), cached on disk."""
    import dataclasses
    import json
    import sys
    from pathlib import Path

    monkeypatch.setenv("FLOWVIZ_CACHE", str(tmp_path / "cache"))
    sys.path.insert(0, str(Path(__file__).parents[1] / "train"))
    from toy_sequence import ToySequence

    from flowcore.train.config import TeacherTrainConfig, load_train_config
    from flowcore.train.data import PairSource
    from flowcore.train.loop import train

    cfg = load_train_config(Path(__file__).parents[1] / "train" / "tiny.yaml")
    # the movers weighted too (teacher.mover_weight), as default_cpu_teacher_160_movers does
    teacher = TeacherTrainConfig(enabled=True, margin_cells=8, mover_weight=5.0)
    cfg = dataclasses.replace(cfg, teacher=teacher)
    src = PairSource(
        cfg.data, cfg.grid, augment=cfg.augment, teacher=cfg.teacher, sequences=[ToySequence(6)]
    )
    T = src.teacher_motion(0, 2)
    assert abs(abs(T[0, 3]) - 0.8) < 0.1
    assert abs(abs(np.rad2deg(np.arctan2(T[1, 0], T[0, 0]))) - 1.0) < 0.3
    assert list((tmp_path / "cache" / "teacher").glob("kiss_*.npy"))
    train(cfg, tmp_path / "run", steps=2, progress=False, source=src)
    log = [json.loads(x) for x in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 2
    for rec in log:
        assert rec["teacher"] > 0 and np.isfinite(rec["teacher_epe_cells"])
        assert 0 < rec["teacher_confidence_mean"] <= 1
