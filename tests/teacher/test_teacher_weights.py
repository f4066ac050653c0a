"""The teacher term's mover weighting (issue 16): movers found in the label itself."""

import math

import pytest
import torch

from flowcore.grid.spec import GridSpec
from flowcore.losses.rigid import motion_flow_cells
from flowcore.teacher.weights import label_movers, mover_weighted_confidence
from flowcore.train.config import TeacherTrainConfig

SPEC = GridSpec(extent_m=160 * 0.15, cell_m=0.15)  # one 160-cell training window


def _label(yaw: float = 0.02, t=(1.2, 0.3), mover=(3.0, -1.0)):
    """A rigid ego flow with one 10 x 10 block moving by ``mover`` cells on top of it."""
    R = torch.tensor([[[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]])
    flow = motion_flow_cells(R, torch.tensor([t]), SPEC)
    flow[:, :, 50:60, 70:80] += torch.tensor(mover).view(1, 2, 1, 1)
    conf = torch.zeros(1, 1, 160, 160)
    conf[:, :, ::3, ::2] = 1.0  # sparse, as occupancy is
    return flow, conf


def test_the_moving_block_and_nothing_else_is_found():
    flow, conf = _label()
    movers = label_movers(flow, conf, SPEC)
    block = torch.zeros_like(movers)
    block[:, :, 50:60, 70:80] = True
    assert torch.equal(movers, block & (conf > 0))


def test_a_rigid_label_has_no_movers_and_weight_one_changes_nothing():
    flow, conf = _label(mover=(0.0, 0.0))
    assert not label_movers(flow, conf, SPEC).any()
    flow, conf = _label()
    assert mover_weighted_confidence(flow, conf, SPEC, mover_weight=1.0) is conf


def test_movers_are_weighted_and_unlabelled_cells_stay_zero():
    flow, conf = _label()
    w = mover_weighted_confidence(flow, conf, SPEC, mover_weight=5.0)
    movers = label_movers(flow, conf, SPEC)
    assert torch.equal(w[movers], torch.full_like(w[movers], 5.0))
    assert torch.equal(w[~movers], conf[~movers])


def test_mover_settings_are_checked():
    assert TeacherTrainConfig(mover_weight=5.0).mover_weight == 5.0
    with pytest.raises(ValueError, match="mover_weight"):
        TeacherTrainConfig(mover_weight=-1.0)
    with pytest.raises(ValueError, match="mover_cells"):
        TeacherTrainConfig(mover_cells=0.0)
