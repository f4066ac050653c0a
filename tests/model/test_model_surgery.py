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
