"""FlowNetC: output shapes, scales and units per configuration, switches, parameter counts,
gradients, shape errors, upsampling."""

from __future__ import annotations

import math

import pytest
import torch

from flowcore.model import FlowNetC, ModelConfig, build_model, upsample_flow
from flowcore.model.correlation import correlation_reference
from flowcore.model.flownetc import init_weights

CONFIGS = {
    "full": ModelConfig(width_mult=0.25),
    "reduced_field": ModelConfig(width_mult=0.25, reduced_field=True),
    "half_res": ModelConfig(width_mult=0.25, half_res=True),
    "reduced_field+half_res": ModelConfig(width_mult=0.25, reduced_field=True, half_res=True),
}
# Output strides, finest first.
STRIDES = {
    "full": [4, 8, 16, 32, 64],
    "reduced_field": [4, 8, 16, 32],
    "half_res": [2, 4, 8, 16, 32, 64],
    "reduced_field+half_res": [2, 4, 8, 16, 32],
}


def _grids(b: int, h: int, w: int, c: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.rand(b, c, h, w), torch.rand(b, c, h, w)


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize(("h", "w"), [(64, 64), (37, 50)])
def test_output_shapes_per_configuration(name, h, w):
    model = build_model(CONFIGS[name]).eval()
    with torch.no_grad():
        flows = model(*_grids(2, h, w))
    assert [tuple(f.shape) for f in flows] == [
        (2, 2, math.ceil(h / s), math.ceil(w / s)) for s in STRIDES[name]
    ]
    assert all(f.dtype == torch.float32 and torch.isfinite(f).all() for f in flows)


def test_400_grid_gives_100_at_quarter_resolution():
    model = build_model(ModelConfig(width_mult=0.25, reduced_field=True)).eval()
    with torch.no_grad():
        flows = model(*_grids(1, 400, 400))
    assert flows[0].shape == (1, 2, 100, 100)
    assert model.total_stride == 32


def test_reduced_field_removes_conv6():
    full, reduced = build_model(CONFIGS["full"]), build_model(CONFIGS["reduced_field"])
    assert {"conv6", "conv6_1"} <= set(full.context_encoder.layers)
    assert not any("conv6" in n or "flow6" in n for n, _ in reduced.named_parameters())
    assert list(reduced.context_encoder.layers)[-1] == "conv5_1"
    assert reduced.decoder.top_level == 5 and full.decoder.top_level == 6


def test_half_res_finest_output_is_half_resolution():
    model = build_model(ModelConfig(width_mult=0.25, reduced_field=True, half_res=True)).eval()
    with torch.no_grad():
        flows = model(*_grids(1, 96, 96))
    assert flows[0].shape[-2:] == (48, 48)
    assert "deconv1" in model.decoder.deconv


@pytest.mark.parametrize(("name", "level"), [("full", 2), ("reduced_field+half_res", 1)])
def test_flows_are_head_outputs_times_stride(name, level):
    # Units: the heads regress level cells; forward returns input cells (x 2^level), cropped.
    model = build_model(CONFIGS[name]).eval()
    raw = {}
    head = model.decoder.predict[f"predict_flow{level}"]
    head.register_forward_hook(lambda _m, _i, out: raw.setdefault("flow", out))
    with torch.no_grad():
        flows = model(*_grids(1, 45, 70))
    h, w = flows[0].shape[-2:]
    torch.testing.assert_close(flows[0], raw["flow"][:, :, :h, :w] * 2**level)


def test_untrained_flow_is_exactly_zero_and_small_with_a_head_gain():
    # Zero flow heads by default (init_weights explains why); a head gain gives small noise.
    torch.manual_seed(0)
    model = build_model(ModelConfig(width_mult=0.5)).eval()
    grids = _grids(1, 128, 128)
    with torch.no_grad():
        assert all(torch.all(f == 0) for f in model(*grids))
        init_weights(model, leaky_slope=0.1, head_gain=0.1)
        flows = model(*grids)
    mean_abs = [f.abs().mean().item() for f in flows]
    assert all(1e-3 < m < 2.0 for m in mean_abs), mean_abs


def test_channels_last_does_not_change_the_result():
    torch.manual_seed(1)
    a = build_model(CONFIGS["half_res"]).eval()
    b = build_model(CONFIGS["half_res"], channels_last=False).eval()
    b.load_state_dict(a.state_dict())
    conv1 = b.feature_encoder.layers["conv1"][0].weight
    assert conv1.is_contiguous() and not conv1.is_contiguous(memory_format=torch.channels_last)
    conv1 = a.feature_encoder.layers["conv1"][0].weight
    assert conv1.is_contiguous(memory_format=torch.channels_last) and not conv1.is_contiguous()
    grids = _grids(2, 40, 52)
    with torch.no_grad():
        for fa, fb in zip(a(*grids), b(*grids), strict=True):
            torch.testing.assert_close(fa, fb, rtol=1e-4, atol=1e-5)


def test_reference_correlation_gives_the_same_network_output():
    torch.manual_seed(2)
    fast = build_model(CONFIGS["reduced_field"]).eval()
    ref = build_model(CONFIGS["reduced_field"], correlation_fn=correlation_reference).eval()
    ref.load_state_dict(fast.state_dict())
    grids = _grids(1, 64, 48)
    with torch.no_grad():
        for fa, fb in zip(fast(*grids), ref(*grids), strict=True):
            torch.testing.assert_close(fa, fb, rtol=1e-4, atol=1e-5)


def test_bf16_autocast_returns_float32_flows():
    model = build_model(CONFIGS["reduced_field"]).eval()
    grids = _grids(1, 64, 64)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        flows = model(*grids)
    assert all(f.dtype == torch.float32 for f in flows)


def test_backward_gives_finite_gradients_everywhere():
    model = build_model(ModelConfig(width_mult=0.25, reduced_field=True, half_res=True))
    init_weights(model, leaky_slope=0.1, head_gain=0.1)  # zero heads pass no input gradient
    g1, g2 = _grids(2, 48, 40)
    g1.requires_grad_(True)
    flows = model(g1, g2)
    sum(f.square().mean() for f in flows).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert torch.isfinite(g1.grad).all() and g1.grad.abs().sum() > 0
    nonzero = sum(bool(p.grad.abs().sum() > 0) for p in model.parameters())
    assert nonzero == len(list(model.parameters()))


def _conv(k: int, cin: int, cout: int, bias: bool = True) -> int:
    return k * k * cin * cout + (cout if bias else 0)


def _param_formula(c_in: int, *, reduced_field: bool, half_res: bool) -> int:
    """FlowNetC's layer table (Dosovitskiy et al. Sec. 3 and its PyTorch ports), width 1."""
    n = _conv(7, c_in, 64) + _conv(5, 64, 128) + _conv(5, 128, 256)  # shared encoder
    n += _conv(1, 256, 32)  # conv_redir
    n += _conv(3, 32 + 441, 256) + _conv(3, 256, 512) + 3 * _conv(3, 512, 512)  # conv3_1..conv5_1
    if reduced_field:
        n += _conv(4, 512, 256) + _conv(3, 512, 2)  # deconv4 from conv5_1, predict_flow5
        n += 3 * _conv(4, 2, 2, bias=False)  # flow up-convolutions 5->4->3->2
    else:
        n += _conv(3, 512, 1024) + _conv(3, 1024, 1024)  # conv6, conv6_1
        n += _conv(4, 1024, 512) + _conv(4, 512 + 512 + 2, 256)  # deconv5, deconv4
        n += _conv(3, 1024, 2) + _conv(3, 1026, 2)  # predict_flow6, 5
        n += 4 * _conv(4, 2, 2, bias=False)
    n += _conv(4, 512 + 256 + 2, 128) + _conv(4, 256 + 128 + 2, 64)  # deconv3, deconv2
    n += _conv(3, 770, 2) + _conv(3, 386, 2) + _conv(3, 128 + 64 + 2, 2)  # predict_flow4, 3, 2
    if half_res:
        n += _conv(4, 194, 32) + _conv(4, 2, 2, bias=False) + _conv(3, 64 + 32 + 2, 2)
    return n


def _count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@pytest.mark.parametrize(
    ("reduced_field", "half_res", "pinned"),
    [(False, False, 39_181_562), (True, False, 14_501_524), (True, True, 14_602_714)],
)
def test_parameter_count_matches_flownetc_table(reduced_field, half_res, pinned):
    cfg = ModelConfig(reduced_field=reduced_field, half_res=half_res)
    model = build_model(cfg)
    assert (
        _count(model) == _param_formula(5, reduced_field=reduced_field, half_res=half_res) == pinned
    )


def test_three_channel_variant_is_the_39_2_million_of_flownetc():
    n = _count(build_model(ModelConfig(in_channels=3)))
    assert n == _param_formula(3, reduced_field=False, half_res=False)
    assert round(n / 1e6, 1) == 39.2


def test_width_mult_scales_convolutions():
    model = build_model(ModelConfig(width_mult=0.5))
    assert model.feature_encoder.layers["conv1"][0].out_channels == 32
    assert model.context_encoder.layers["conv6_1"][0].out_channels == 512
    assert model.redir[0].out_channels == 16
    assert model.context_encoder.layers["conv3_1"][0].in_channels == 16 + 441


def test_shape_errors_name_the_shapes():
    model: FlowNetC = build_model(CONFIGS["reduced_field"])
    g = torch.zeros(1, 5, 32, 32)
    with pytest.raises(ValueError, match=r"3 channels.*expects 5.*\(1, 3, 32, 32\)"):
        model(torch.zeros(1, 3, 32, 32), torch.zeros(1, 3, 32, 32))
    with pytest.raises(ValueError, match=r"batch.*\(1, 5, 32, 32\).*\(2, 5, 32, 32\)"):
        model(g, torch.zeros(2, 5, 32, 32))
    with pytest.raises(ValueError, match=r"sizes.*\(1, 5, 32, 32\).*\(1, 5, 32, 40\)"):
        model(g, torch.zeros(1, 5, 32, 40))
    with pytest.raises(ValueError, match=r"\(5, 32, 32\)"):
        model(torch.zeros(5, 32, 32), torch.zeros(5, 32, 32))


def test_upsample_flow_interpolates_without_rescaling():
    flow = torch.zeros(2, 2, 25, 25)
    flow[:, 0], flow[:, 1] = 3.0, -1.5  # constant flow in input cells stays the same value
    full = upsample_flow(flow, (100, 100))
    assert full.shape == (2, 2, 100, 100)
    torch.testing.assert_close(full[:, 0], torch.full((2, 100, 100), 3.0))
    torch.testing.assert_close(full[:, 1], torch.full((2, 100, 100), -1.5))
    ramp = torch.arange(4.0).view(1, 1, 1, 4).expand(1, 2, 4, 4)
    up = upsample_flow(ramp, torch.Size([8, 8]))
    assert up.min() == 0 and up.max() == 3  # bilinear: no new extremes


def test_upsample_flow_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\(1, 3, 4, 4\)"):
        upsample_flow(torch.zeros(1, 3, 4, 4), (8, 8))
    with pytest.raises(ValueError, match="size"):
        upsample_flow(torch.zeros(1, 2, 4, 4), (8,))
