"""Transform-consistency distillation (``distill`` in a grid config): the exact target that
carries a teacher's flow through a known relative rotation, shift and moved rectangles."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from toy_sequence import ToySequence

from flowcore.grid.spec import GridSpec
from flowcore.model import build_model
from flowcore.train.augment import PairAugmentation, rotate_points
from flowcore.train.checkpoint import save_checkpoint
from flowcore.train.config import (
    AugmentConfig,
    DistillConfig,
    ProxyConfig,
    TrainConfig,
    load_train_config,
)
from flowcore.train.data import PairSource
from flowcore.train.distill import (
    MovedPatch,
    distill_batch,
    distill_target,
    distill_weight,
    move_patches,
    relative_transform_colrow,
    teacher_residual,
)
from flowcore.train.loop import train

TINY = Path(__file__).with_name("tiny.yaml")


def _cell(spec, xy, yaw, shift, origin):
    """(N, 2) window (col, row) of points turned by yaw, in a grid moved by shift (rows, cols)."""
    pts = np.concatenate([xy, np.zeros((len(xy), 2))], axis=1)
    cr = spec.xy_to_colrow(rotate_points(pts, yaw)[:, :2])
    return cr + np.array([shift[1] - origin[1], shift[0] - origin[0]])


@pytest.mark.parametrize("yaw_deg,rel_deg", [(0.0, 2.0), (7.0, -3.0), (-10.0, 0.0)])
def test_the_transform_maps_each_point_from_the_reference_grid_to_the_students(yaw_deg, rel_deg):
    spec = GridSpec(extent_m=60.0, cell_m=0.15)
    xy = np.random.default_rng(0).uniform(-29, 29, (500, 2))
    yaw, rel = np.deg2rad(yaw_deg), np.deg2rad(rel_deg)
    shift, rel_shift, origin = (3, -5), (-2, 4), (100, 37)
    M = relative_transform_colrow(spec, rel, shift, rel_shift, origin).astype(np.float64)
    p_ref = _cell(spec, xy, yaw, shift, origin)
    p_student = _cell(
        spec, xy, yaw + rel, (shift[0] + rel_shift[0], shift[1] + rel_shift[1]), origin
    )
    np.testing.assert_allclose(p_ref @ M[:, :2].T + M[:, 2], p_student, atol=1e-6)


def test_moved_patches_carry_their_content_and_mark_what_they_cover():
    layers = np.zeros((2, 10, 12), dtype=np.float32)
    layers[:, 2:4, 3:6] = 1.0
    out, covered = move_patches(layers, [MovedPatch(2, 4, 3, 6, d_rows=3, d_cols=-2)])
    assert out[:, 2:4, 3:6].sum() == 0  # left behind: empty
    assert (out[:, 5:7, 1:4] == 1).all() and out.sum() == layers.sum()
    assert covered.sum() == 6 and covered[5:7, 1:4].all()
    # a patch pushed over the border is clipped, not wrapped
    out, covered = move_patches(layers, [MovedPatch(2, 4, 3, 6, d_rows=-3, d_cols=0)])
    assert out.sum() == 2 * 3 * 1 and covered[0, 3:6].all() and covered.sum() == 3


def test_the_target_is_the_teachers_flow_through_the_transform_and_the_patches():
    h = w = 16
    f = torch.zeros(1, 2, h, w)
    f[:, 1] = 2.0  # the teacher: everything moves 2 rows down
    M = torch.tensor([[[1.0, 0.0, 1.0], [0.0, 1.0, -1.0]]])  # then 1 col right, 1 row up
    patch = MovedPatch(row0=6, row1=9, col0=4, col1=8, d_rows=0, d_cols=3)
    target, moved = distill_target(f, M, [[patch]])
    # rigid part: (+1 col, 2 - 1 = +1 row) everywhere outside the patch
    assert torch.allclose(target[0, :, 0, 0], torch.tensor([1.0, 1.0]))
    # a frame-1 cell at (row 5, col 4) lands at (row 6, col 5) of the rigid grid: in the patch
    assert moved[0, 0, 5, 4] and torch.allclose(target[0, :, 5, 4], torch.tensor([4.0, 1.0]))
    assert int(moved.sum()) == 3 * 4
    covered = torch.zeros(1, 1, h, w, dtype=torch.bool)
    covered[0, 0, 6:9, 8:12] = True
    occ = torch.ones(1, 1, h, w)
    res = torch.zeros(1, 1, h, w)
    weight = distill_weight(target, moved, occ, covered, res, 0.1)
    # the patch's own content may land under it; unmoved content landing there is hidden
    assert weight[0, 0, 5, 4] == 1
    assert weight[0, 0, 5, 10] == 0 and weight[0, 0, 5, 11] == 1 - float(covered[0, 0, 6, 12])
    # outside the window after the move, unoccupied, or unexplained by the teacher: no target
    assert weight[0, 0, 15, 0] == 0
    occ[0, 0, 0, 0] = 0
    res[0, 0, 1, 1] = 0.5
    weight = distill_weight(target, moved, occ, covered, res, 0.1)
    assert weight[0, 0, 0, 0] == 0 and weight[0, 0, 1, 1] == 0 and weight[0, 0, 2, 2] == 1


def test_the_teacher_residual_is_zero_where_its_flow_explains_the_pair():
    g1 = torch.rand(1, 3, 12, 12)
    g2 = torch.roll(g1, shifts=2, dims=-1)  # content moves 2 columns right
    f = torch.zeros(1, 2, 12, 12)
    f[:, 0] = 2.0
    r = teacher_residual(g1, g2, f)
    assert r[..., :, :10].max() < 1e-5 and teacher_residual(g1, g2, f * 0)[..., :10].mean() > 0.1


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    cfg = load_train_config(TINY)
    teacher = tmp_path_factory.mktemp("teacher") / "teacher.pt"
    torch.manual_seed(0)
    save_checkpoint(teacher, build_model(cfg.model), cfg.model, step=0)
    return dataclasses.replace(
        cfg,
        data=dataclasses.replace(cfg.data, crop_cells=96),
        augment=AugmentConfig(
            enabled=True,
            rotation_deg=0.0,
            translation_m=0.0,
            relative_rotation_deg=2.0,
            relative_shift_cells=4,
        ),
        distill=DistillConfig(teacher=str(teacher), patches=2, residual_max=10.0),
    )


def _source(config):
    return PairSource(config.data, config.grid, augment=config.augment, sequences=[ToySequence(6)])


def test_a_distill_batch_is_the_pair_the_source_would_give_plus_the_reference(config):
    src = _source(config)
    b = distill_batch(src, 3, config.distill, batch_size=2, seed=0)
    plain = src.batch(3, batch_size=2, seed=0)
    assert torch.equal(b.g1, plain[0]) and b.g2_ref.shape == b.g2.shape == (2, 5, 96, 96)
    assert b.transform.shape == (2, 2, 3) and b.covered.shape == (2, 1, 96, 96)
    assert all(len(p) <= 2 for p in b.patches) and any(b.patches)
    # without patches and relative motion the student's second grid is the reference
    pair, aug, origin = src.draw(0, 0)
    x1, x2, o1, o2, x2r, o2r = src.sample(
        pair, PairAugmentation(), crop_origin=origin, with_reference=True
    )
    assert np.array_equal(x2, x2r) and np.array_equal(o2, o2r)


def test_training_with_a_teacher_logs_the_distill_terms(tmp_path, config):
    train(config, tmp_path, steps=2, progress=False, source=_source(config))
    log = [json.loads(x) for x in (tmp_path / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 2
    for rec in log:
        assert rec["distill"] > 0 and rec["distill_epe_cells"] > 0 and 0 < rec["distill_kept"] <= 1
        assert "data" in rec and "motion" in rec


def test_distill_config_is_checked():
    with pytest.raises(ValueError, match="exclusive"):
        TrainConfig(distill=DistillConfig(teacher="x.pt"), proxy=ProxyConfig(method="dis", steps=1))
    with pytest.raises(ValueError, match="patch_rows"):
        DistillConfig(patch_rows=(9, 3))
    with pytest.raises(ValueError, match="patches"):
        DistillConfig(patches=-1)
    assert not DistillConfig().enabled and DistillConfig(teacher="default").enabled


def test_the_shipped_distill_recipe_loads_with_the_stage_1_network_as_teacher():
    from flowcore.train.config import shipped_config_path

    cfg = load_train_config(shipped_config_path("default_cpu_distill"))
    base = load_train_config(shipped_config_path("default_cpu"))
    assert cfg.distill.enabled and cfg.distill.teacher == "runs/default/checkpoint.pt"
    assert cfg.model == base.model and cfg.data == base.data  # the teacher's network and data
    assert cfg.augment.rotation_deg == 0 and cfg.augment.relative_rotation_deg > 0
