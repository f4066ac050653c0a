"""Narrowing the correlation window carries the wide network's weights exactly: the kept
channels are the same displacements, and with the dropped ones' weights at zero the two
networks give the same flow."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from flowcore.model import ModelConfig, build_model, correlation_reference
from flowcore.model.surgery import (
    CONV3_1_WEIGHT,
    kept_displacement_channels,
    narrow_correlation,
    widen_correlation,
)

WIDE = ModelConfig(width_mult=0.125, reduced_field=True, max_displacement=8, corr_stride=2)
NARROW = dataclasses.replace(WIDE, max_displacement=4)


def test_kept_channels_are_the_same_displacements():
    torch.manual_seed(0)
    f1, f2 = torch.rand(1, 6, 12, 12), torch.rand(1, 6, 12, 12)
    wide = correlation_reference(f1, f2, max_displacement=8, stride=2)
    narrow = correlation_reference(f1, f2, max_displacement=4, stride=2)
    idx = kept_displacement_channels(WIDE, NARROW)
    assert len(idx) == 25 and idx[12] == 40  # the centre (0, 0) of 5 x 5 is the centre of 9 x 9
    assert torch.equal(wide[:, idx], narrow)


def test_narrowed_network_equals_the_wide_one_when_the_dropped_weights_are_zero():
    torch.manual_seed(1)
    wide = build_model(WIDE).double().eval()
    state = {k: torch.randn_like(v) * 0.1 for k, v in wide.state_dict().items()}
    redir = state[CONV3_1_WEIGHT].shape[1] - WIDE.corr_channels
    dropped = sorted(set(range(WIDE.corr_channels)) - set(kept_displacement_channels(WIDE, NARROW)))
    with torch.no_grad():
        state[CONV3_1_WEIGHT][:, [redir + k for k in dropped]] = 0.0
    wide.load_state_dict(state)
    narrow = build_model(NARROW).double().eval()
    narrow.load_state_dict(narrow_correlation(state, WIDE, NARROW), strict=True)
    g1, g2 = torch.rand(1, 5, 64, 64).double(), torch.rand(1, 5, 64, 64).double()
    with torch.no_grad():
        a, b = wide(g1, g2)[0], narrow(g1, g2)[0]
    assert a.abs().max() > 0
    torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-9)  # float64: summation order only


def test_the_input_state_is_not_changed():
    state = build_model(WIDE).state_dict()
    before = state[CONV3_1_WEIGHT].clone()
    out = narrow_correlation(state, WIDE, NARROW)
    assert torch.equal(state[CONV3_1_WEIGHT], before)
    assert out[CONV3_1_WEIGHT].shape[1] == before.shape[1] - WIDE.corr_channels + 25


@pytest.mark.parametrize(
    ("narrow", "match"),
    [
        (dataclasses.replace(WIDE, max_displacement=12), "cannot widen"),
        (dataclasses.replace(NARROW, width_mult=0.25), "only max_displacement"),
        (dataclasses.replace(WIDE, max_displacement=4, corr_stride=1), "only max_displacement"),
    ],
)
def test_other_changes_are_refused(narrow, match):
    with pytest.raises(ValueError, match=match):
        narrow_correlation(build_model(WIDE).state_dict(), WIDE, narrow)


def test_widening_with_zeros_gives_the_narrow_flow_and_narrowing_undoes_it():
    torch.manual_seed(2)
    narrow = build_model(NARROW).double().eval()
    state = {k: torch.randn_like(v) * 0.1 for k, v in narrow.state_dict().items()}
    narrow.load_state_dict(state)
    wide = build_model(WIDE).double().eval()
    wide.load_state_dict(widen_correlation(state, NARROW, WIDE), strict=True)
    g1, g2 = torch.rand(1, 5, 64, 64).double(), torch.rand(1, 5, 64, 64).double()
    with torch.no_grad():
        torch.testing.assert_close(wide(g1, g2)[0], narrow(g1, g2)[0], rtol=1e-9, atol=1e-9)
    back = narrow_correlation(widen_correlation(state, NARROW, WIDE), WIDE, NARROW)
    assert all(torch.equal(back[k], state[k]) for k in state)


def test_a_narrower_width_keeps_the_strongest_channels_and_what_reads_them():
    from flowcore.model.surgery import narrow_width

    wide_cfg = ModelConfig(width_mult=0.25, reduced_field=True, max_displacement=4)
    narrow_cfg = dataclasses.replace(wide_cfg, width_mult=0.125)
    torch.manual_seed(3)
    wide = build_model(wide_cfg).double().eval()
    state = {k: torch.randn_like(v) for k, v in wide.state_dict().items()}
    # channels the cut drops carry nothing in the wide network (zero filter and bias, so
    # LeakyReLU gives 0): then the encoder chain is exact
    for name, n_keep in (("conv1", 8), ("conv2", 16)):
        w, b = (state[f"feature_encoder.layers.{name}.0.{p}"] for p in ("weight", "bias"))
        keep = torch.topk(w.abs().sum(dim=(1, 2, 3)), n_keep).indices
        drop = sorted(set(range(w.shape[0])) - set(keep.tolist()))
        w[drop], b[drop] = 0.0, 0.0
    wide.load_state_dict(state)
    cut = narrow_width(state, wide_cfg, narrow_cfg)
    narrow = build_model(narrow_cfg).double().eval()
    narrow.load_state_dict(cut, strict=True)
    # the encoder is a chain: its kept features are exactly the wide one's at the kept channels
    w3 = state["feature_encoder.layers.conv3.0.weight"]
    k3 = torch.sort(torch.topk(w3.abs().sum(dim=(1, 2, 3)), 32).indices).values
    x = torch.rand(1, 5, 64, 64).double()
    with torch.no_grad():
        a = wide.feature_encoder(x)["conv3"][:, k3]
        b = narrow.feature_encoder(x)["conv3"]
    torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-9)
    # the finest flow head reads [conv2 skip, deconv2, up-convolved flow] of the wide layout
    w2 = state["feature_encoder.layers.conv2.0.weight"]
    k2 = torch.sort(torch.topk(w2.abs().sum(dim=(1, 2, 3)), 16).indices).values
    d2 = state["decoder.deconv.deconv2.0.weight"]  # (in, out, 4, 4)
    kd = torch.sort(torch.topk(d2.abs().sum(dim=(0, 2, 3)), 8).indices).values
    idx = torch.cat([k2, 32 + kd, torch.tensor([32 + 16, 32 + 16 + 1])])
    p2 = state["decoder.predict.predict_flow2.weight"]
    assert torch.equal(cut["decoder.predict.predict_flow2.weight"], p2[:, idx])


def test_a_wider_width_or_another_change_is_refused():
    from flowcore.model.surgery import narrow_width

    cfg = ModelConfig(width_mult=0.125, reduced_field=True, max_displacement=4)
    state = build_model(cfg).state_dict()
    with pytest.raises(ValueError, match="cannot widen"):
        narrow_width(state, cfg, dataclasses.replace(cfg, width_mult=0.25))
    with pytest.raises(ValueError, match="only width_mult"):
        narrow_width(state, cfg, dataclasses.replace(cfg, width_mult=0.0625, half_res=True))
