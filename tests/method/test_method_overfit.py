"""Overfitting one twin pair with the self-supervised losses (no ground truth in the loss)
halves the end-point error against the twin's ground-truth flow.

History: with weights 1 : 1 : 1, random flow heads and off-grid targets paying eps(0),
this stayed at EPE ~7 cells (docs/losses.md); the defaults now learn it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.grid import compute_grid, normalise_layers
from flowcore.grid.gt import rasterise_gt
from flowcore.grid.spec import GridSpec
from flowcore.losses import LossConfig, compute_losses, upsample_flow
from flowcore.model import ModelConfig, build_model
from flowcore.sim.twin import open_twin
from flowcore.train.blur import blur_layers

# a trained network's numbers, or float kernels: CI also runs these on an emulated AVX2 CPU
pytestmark = pytest.mark.numerics

SPEC = GridSpec(extent_m=19.2, cell_m=0.15)  # 128 x 128: sized down for a CPU test


def _epe(flow: torch.Tensor, gt, valid) -> float:
    f = flow[0].detach().numpy()
    err = np.sqrt(((f - gt) ** 2).sum(0))
    return float(err[valid > 0].mean())


@pytest.mark.slow
def test_few_hundred_steps_halve_epe_on_one_pair():
    torch.manual_seed(0)
    seq = open_twin("09")
    f1, f2 = seq.frame(10), seq.frame(11)
    gt = rasterise_gt(f1, f2, SPEC)
    x1 = torch.from_numpy(normalise_layers(compute_grid(f1.points_lidar, SPEC)))[None]
    x2 = torch.from_numpy(normalise_layers(compute_grid(f2.points_lidar, SPEC)))[None]
    o1, o2 = (x1[:, :1] > 0).float(), (x2[:, :1] > 0).float()
    b1, b2 = blur_layers(x1, 2.0), blur_layers(x2, 2.0)
    model = build_model(ModelConfig(width_mult=0.25, reduced_field=True))
    opt = torch.optim.Adam(model.parameters(), lr=3e-4)
    cfg = LossConfig()  # the defaults: see LossConfig for the measured weights
    with torch.no_grad():
        before = _epe(upsample_flow(model(x1, x2)[0], SPEC.shape), gt.flow, gt.valid)
    for _ in range(250):
        r = compute_losses(
            b1,
            b2,
            model(b1, b2),
            model(b2, b1),
            occupancy_1=o1,
            occupancy_2=o2,
            config=cfg,
            spec=SPEC,
        )
        opt.zero_grad()
        r.total.backward()
        opt.step()
    with torch.no_grad():
        after = _epe(upsample_flow(model(x1, x2)[0], SPEC.shape), gt.flow, gt.valid)
    assert before > 2.0  # the pair really moves (cells)
    assert after <= 0.5 * before, (before, after)


def test_loss_minimum_of_a_constant_flow_is_the_true_ego_flow():
    """Gradient descent on a free constant flow (2 numbers per direction) under the full
    objective ends within a cell of the pair's true mean flow: the loss points the right way."""
    seq = open_twin("09")
    f1, f2 = seq.frame(10), seq.frame(11)
    gt = rasterise_gt(f1, f2, SPEC)
    x1 = torch.from_numpy(normalise_layers(compute_grid(f1.points_lidar, SPEC)))[None]
    x2 = torch.from_numpy(normalise_layers(compute_grid(f2.points_lidar, SPEC)))[None]
    o1, o2 = (x1[:, :1] > 0).float(), (x2[:, :1] > 0).float()
    b1, b2 = blur_layers(x1, 2.0), blur_layers(x2, 2.0)
    p = torch.zeros(2, requires_grad=True)
    q = torch.zeros(2, requires_grad=True)
    opt = torch.optim.Adam([p, q], lr=0.2)
    for _ in range(60):
        fw = p.view(1, 2, 1, 1).expand(1, 2, 32, 32)
        bw = q.view(1, 2, 1, 1).expand(1, 2, 32, 32)
        r = compute_losses(
            b1, b2, [fw], [bw], occupancy_1=o1, occupancy_2=o2, config=LossConfig(), spec=SPEC
        )
        opt.zero_grad()
        r.total.backward()
        opt.step()
    true_mean = gt.flow[:, gt.valid > 0].mean(axis=1)
    assert np.abs(true_mean).max() > 3.0
    assert np.abs(p.detach().numpy() - true_mean).max() < 1.0, (p, true_mean)
