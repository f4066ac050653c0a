"""The backend network: shapes, finite motion parameters, gradients through the motion term."""

from __future__ import annotations

import pytest
import torch

from flowcore.camera.backend import BackendConfig, build_backend
from flowcore.camera.fundamental import reference_mask
from flowcore.camera.motion import motion_consistency_loss, reference_regulariser
from flowcore.losses.robust import eps

K = torch.tensor([[90.0, 0.0, 64.0], [0.0, 90.0, 24.0], [0.0, 0.0, 1.0]])


def _inputs(b=2, h=48, w=128):
    g = torch.Generator().manual_seed(0)
    im1 = torch.rand(b, 3, h, w, generator=g)
    return (
        im1,
        torch.roll(im1, 1, -1),
        torch.rand(b, 1, h, w, generator=g),
        torch.randn(b, 2, h, w, generator=g),
    )


@pytest.mark.parametrize("use_flow", [True, False])
def test_forward_gives_a_finite_motion_and_mask(use_flow):
    net = build_backend(BackendConfig(width=8, use_flow_input=use_flow))
    im1, im2, ref, flow = _inputs()
    with torch.no_grad():
        out = net(im1, im2, ref, flow if use_flow else None)
    assert out.params.shape == (2, 5) and torch.isfinite(out.params).all()
    assert out.R.shape == (2, 3, 3) and out.t_unit.shape == (2, 3)
    assert torch.allclose(out.t_unit.norm(dim=1), torch.ones(2))
    assert out.motion_mask.shape == (2, 1, 48, 128)
    assert float(out.motion_mask.min()) > 0 and float(out.motion_mask.max()) < 1
    # untrained: "straight ahead, no rotation" (zero-initialised regression)
    assert torch.allclose(out.params, torch.zeros(2, 5))


def test_motion_term_sends_finite_gradients_to_every_backend_layer():
    torch.manual_seed(0)
    net = build_backend(BackendConfig(width=8))
    with torch.no_grad():  # leave the zero start, as after some training
        net.fc.weight.normal_(0.0, 0.01)
    im1, im2, _, flow = _inputs()
    flow.requires_grad_()
    out = net(im1, im2, torch.ones(2, 1, 48, 128), flow)
    F = out.fundamental(K)
    m_ref = reference_mask(torch.rand(2, 1, 48, 128) * 2.0)
    robust, reg = motion_consistency_loss(flow, F, out.motion_mask, m_ref=m_ref)
    assert torch.isfinite(robust) and torch.isfinite(reg)
    (robust + reg).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert float(net.fc.weight.grad.abs().sum()) > 0
    assert flow.grad is not None and torch.isfinite(flow.grad).all()


def test_reference_regulariser_is_eps_at_target_one_and_zero_at_the_target():
    m = torch.linspace(0, 1, 11)
    assert torch.allclose(reference_regulariser(m, torch.ones_like(m)), eps(m))
    at_target = reference_regulariser(m, m)
    assert torch.allclose(at_target, torch.full_like(m, 1e-3**0.45))


def test_bad_inputs_raise():
    net = build_backend(BackendConfig(width=4))
    im1, im2, ref, flow = _inputs(1, 32, 64)
    with pytest.raises(ValueError, match="flow"):
        net(im1, im2, ref)
    with pytest.raises(ValueError, match="ref_mask"):
        net(im1, im2, ref[..., :10], flow)
