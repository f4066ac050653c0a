"""The teacher's motion check (flowcore.teacher.check): the grids' DIS flow, robustly
fitted, tells a true ego motion from a standstill reported by a failed odometry."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "train"))
from toy_sequence import ToySequence  # noqa: E402

from flowcore.conventions import invert_se3  # noqa: E402
from flowcore.eval.baselines import layer_image_u8  # noqa: E402
from flowcore.grid import compute_grid  # noqa: E402
from flowcore.grid.spec import GridSpec  # noqa: E402
from flowcore.teacher.check import (  # noqa: E402
    flow_motion_2d,
    motion_disagreement_m,
    sequence_disagreements_m,
)

SPEC = GridSpec(extent_m=38.4, cell_m=0.15)


@pytest.fixture(scope="module")
def toy():
    seq = ToySequence(4)  # 0.8 m and 1 deg per frame
    images = [layer_image_u8(compute_grid(seq.frame(i).points_lidar, SPEC)) for i in range(4)]
    return seq, images


def _true(seq, i):
    return invert_se3(seq.poses()[i + 1]) @ seq.poses()[i]


def test_the_flow_fit_finds_the_true_motion(toy):
    seq, images = toy
    R, t = flow_motion_2d(images[0], images[1], SPEC)
    T = _true(seq, 0)
    assert np.linalg.norm(t - T[:2, 3]) < 0.1  # 0.8 m per frame, fitted to 10 cm
    assert abs(np.degrees(np.arctan2(R[1, 0], R[0, 0]) - np.arctan2(T[1, 0], T[0, 0]))) < 0.3


def test_a_reported_standstill_disagrees_and_the_true_motion_agrees(toy):
    seq, images = toy
    assert motion_disagreement_m(_true(seq, 1), images[1], images[2], SPEC) < 0.1
    assert motion_disagreement_m(np.eye(4), images[1], images[2], SPEC) > 0.6


def test_an_empty_grid_gives_no_fit_and_infinite_disagreement():
    empty = np.zeros((SPEC.size, SPEC.size), np.uint8)
    assert flow_motion_2d(empty, empty, SPEC) is None
    assert motion_disagreement_m(np.eye(4), empty, empty, SPEC) == float("inf")


def test_the_sequence_check_is_cached(toy, tmp_path):
    seq, images = toy
    poses = seq.poses()
    poses_bad = poses.copy()
    poses_bad[2] = poses_bad[1]  # the odometry stood still between frames 1 and 2
    cache = tmp_path / "check.npy"
    d = sequence_disagreements_m(images, poses_bad, SPEC, cache=cache)
    assert d.shape == (3,) and d[0] < 0.1 and d[1] > 0.6
    assert cache.is_file()
    again = sequence_disagreements_m(lambda i: 1 / 0, poses_bad, SPEC, cache=cache)
    np.testing.assert_array_equal(again, d)  # read back, no image computed


def test_a_training_pair_whose_odometry_fails_the_check_gets_no_teacher_label(
    tmp_path, monkeypatch
):
    """PairSource zeroes the teacher's confidence on a pair whose odometry disagrees with
    the grids (here the odometry is made to stand still), and keeps it elsewhere."""
    import dataclasses

    from flowcore.train.config import TeacherTrainConfig, load_train_config
    from flowcore.train.data import PairSource

    monkeypatch.setenv("FLOWVIZ_CACHE", str(tmp_path / "cache"))
    cfg = load_train_config(Path(__file__).parents[1] / "train" / "tiny.yaml")
    cfg = dataclasses.replace(
        cfg,
        teacher=TeacherTrainConfig(enabled=True, margin_cells=8),
        augment=dataclasses.replace(cfg.augment, enabled=False),
        data=dataclasses.replace(cfg.data, crop_cells=64),
    )
    seq = ToySequence(4)
    src = PairSource(cfg.data, cfg.grid, augment=cfg.augment, teacher=cfg.teacher, sequences=[seq])
    true = seq.poses()
    # pair (1, 2) a standstill, the other pairs' motions right
    src._teacher_poses[0] = np.concatenate([true[:2], true[1:3]])
    assert [src.teacher_trusted(0, i) for i in range(3)] == [True, False, True]
    confs = {}
    for pair in range(3):
        _, aug, origin = src.draw(pair, 0)
        out = src.sample(pair, aug, crop_origin=origin, with_teacher=True)
        confs[src.pairs[pair][1]] = out[5]
    assert confs[1].max() == 0.0
    assert confs[0].max() > 0.0 and confs[2].max() > 0.0
    off = dataclasses.replace(cfg.teacher, max_motion_disagreement_m=None)
    assert PairSource(cfg.data, cfg.grid, teacher=off, sequences=[seq]).teacher_trusted(0, 1)


def test_a_tall_cell_whose_residual_no_evidence_explains_is_doubted():
    """DIS says a tall block moved 3 cells, the heights say it did not (the ego motion,
    zero here, explains them): with ``doubt_tall_residual`` the block gets confidence 0
    (neither static nor moving is trusted), without it the static label of confidence 1."""
    from flowcore.teacher.flow import TeacherConfig, teacher_flow

    a = np.zeros((64, 64), np.uint8)
    a[20:30, 20:30] = 200
    ego = np.zeros((2, 64, 64), np.float32)
    dis_ab = np.zeros_like(ego)
    dis_ab[0, 20:30, 20:30] = 3.0
    dis_ba = -dis_ab
    on = teacher_flow(a, a.copy(), ego, dis_ab, dis_ba, TeacherConfig())
    off = teacher_flow(a, a.copy(), ego, dis_ab, dis_ba, TeacherConfig(doubt_tall_residual=False))
    assert on.confidence[20:30, 20:30].max() == 0.0
    assert off.confidence[20:30, 20:30].min() == 1.0
    np.testing.assert_array_equal(on.flow, off.flow)  # the flow itself is the same
    with pytest.raises(ValueError, match="doubt_tall_residual"):
        TeacherConfig(doubt_tall_residual="yes")
