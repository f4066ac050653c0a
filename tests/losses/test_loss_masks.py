"""Motion mask 1 - tanh(|r|^2) and the Sobel-based spatial mask, on hand-made inputs."""

from __future__ import annotations

import math

import torch

from flowcore.grid.spec import GridSpec
from flowcore.losses import motion_mask, motion_residual, spatial_mask


def test_motion_mask_pinned_values():
    u = torch.tensor([0.0, 0.25, 1.0, 4.0], dtype=torch.float64)
    expected = torch.tensor(
        [1.0 - math.tanh(x) for x in (0.0, 0.25, 1.0, 4.0)], dtype=torch.float64
    )
    torch.testing.assert_close(motion_mask(u), expected, rtol=1e-12, atol=1e-15)


def test_motion_mask_stays_positive_for_large_residuals_in_float32():
    u = torch.tensor([10.0, 20.0, 40.0])
    assert torch.all(1.0 - torch.tanh(u) == 0.0)  # why the sigmoid form is used
    m = motion_mask(u)
    assert torch.all(m > 0)
    torch.testing.assert_close(m[0], torch.tensor(2.0 * math.exp(-20.0)), rtol=1e-5, atol=0)


def test_residual_in_metres_is_cells_times_cell_size():
    spec = GridSpec(extent_m=9.6, cell_m=0.15)
    motion = torch.zeros(1, 2, 4, 4)
    flow = torch.zeros(1, 2, 4, 4)
    flow[:, 0] = 2.0  # two columns = -0.3 m along y
    r_cells = motion_residual(motion, flow, spec=spec)
    r_m = motion_residual(motion, flow, spec=spec, unit="metres")
    torch.testing.assert_close(r_cells[:, 0], torch.full((1, 4, 4), -2.0))
    torch.testing.assert_close(r_m[:, 1], torch.full((1, 4, 4), 0.3))  # dy = -d_col * cell
    torch.testing.assert_close(r_m.square().sum(1), 0.15**2 * r_cells.square().sum(1))


def test_spatial_mask_uniform_is_one():
    for v in (0.0, 0.3, 1.0):
        torch.testing.assert_close(
            spatial_mask(torch.full((2, 1, 6, 6), v)), torch.ones(2, 1, 6, 6)
        )


def test_spatial_mask_is_zero_on_a_sharp_edge_and_scales_with_step():
    m = torch.ones(1, 1, 8, 8, dtype=torch.float64)
    m[..., :, 4:] = 0.0  # moving on the right half
    s = spatial_mask(m)
    # the two columns straddling the edge see the full step (response 4 / 4 = 1)
    torch.testing.assert_close(s[..., :, 3:5], torch.zeros(1, 1, 8, 2, dtype=torch.float64))
    torch.testing.assert_close(s[..., :, :3], torch.ones(1, 1, 8, 3, dtype=torch.float64))
    torch.testing.assert_close(s[..., :, 5:], torch.ones(1, 1, 8, 3, dtype=torch.float64))
    # a half step halves the response; the transposed edge acts the same
    half = spatial_mask(0.5 + 0.5 * m)
    torch.testing.assert_close(
        half[..., :, 3:5], torch.full((1, 1, 8, 2), 0.5, dtype=torch.float64)
    )
    torch.testing.assert_close(spatial_mask(m.transpose(-1, -2)), s.transpose(-1, -2))


def test_spatial_mask_in_unit_range_and_differentiable():
    m = torch.rand(2, 1, 10, 10, dtype=torch.float64, requires_grad=True)
    s = spatial_mask(m)
    assert s.min() >= 0 and s.max() <= 1
    s.sum().backward()
    assert torch.isfinite(m.grad).all()
    flat = torch.ones(1, 1, 5, 5, requires_grad=True)
    spatial_mask(flat).sum().backward()
    assert torch.isfinite(flat.grad).all()
