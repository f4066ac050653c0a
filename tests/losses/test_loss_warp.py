"""backward_warp and border_mask: hand-checkable cases on the cell-centre convention."""

from __future__ import annotations

import pytest
import torch

from flowcore.losses import backward_warp, border_mask


def _image(b=2, c=3, h=7, w=9):
    return torch.randn(b, c, h, w, dtype=torch.float64)


def test_zero_flow_is_identity():
    img = _image()
    flow = torch.zeros(2, 2, 7, 9, dtype=torch.float64)
    # equal up to the rounding of grid_sample's coordinate normalisation
    torch.testing.assert_close(backward_warp(img, flow), img, rtol=0, atol=1e-12)
    assert torch.equal(border_mask(flow), torch.ones(2, 1, 7, 9, dtype=torch.float64))


def test_constant_integer_flow_shifts_exactly():
    img = _image()
    flow = torch.zeros(2, 2, 7, 9, dtype=torch.float64)
    flow[:, 0] = 2.0  # two columns right
    flow[:, 1] = -1.0  # one row up
    out = backward_warp(img, flow)
    # frame-1 cell (r, c) reads frame-2 cell (r - 1, c + 2)
    torch.testing.assert_close(out[:, :, 1:, :-2], img[:, :, :-1, 2:], rtol=0, atol=1e-12)
    mask = border_mask(flow)
    expected = torch.zeros(2, 1, 7, 9, dtype=torch.float64)
    expected[:, :, 1:, :-2] = 1.0
    assert torch.equal(mask, expected)
    # outside the grid reads zeros (up to rounding at the edge cells)
    assert out[:, :, 0, :].abs().max() < 1e-12 and out[:, :, :, -2:].abs().max() < 1e-12


def test_half_cell_flow_averages_neighbours():
    img = _image(b=1, c=1)
    flow = torch.zeros(1, 2, 7, 9, dtype=torch.float64)
    flow[:, 0] = 0.5
    out = backward_warp(img, flow)
    torch.testing.assert_close(out[..., :-1], 0.5 * (img[..., :-1] + img[..., 1:]))


def test_gradient_reaches_the_flow():
    img = _image(b=1, c=2)
    flow = (0.3 * torch.randn(1, 2, 7, 9, dtype=torch.float64)).requires_grad_()
    backward_warp(img, flow).square().sum().backward()
    assert torch.isfinite(flow.grad).all() and flow.grad.abs().sum() > 0


def test_shape_errors_name_shapes():
    with pytest.raises(ValueError, match=r"\(1, 3, 7, 9\)"):
        backward_warp(torch.zeros(1, 1, 7, 9), torch.zeros(1, 3, 7, 9))
    with pytest.raises(ValueError, match="image_2"):
        backward_warp(torch.zeros(1, 1, 5, 9), torch.zeros(1, 2, 7, 9))
