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
