"""The FlowNetC correlation: every formulation against the reference, the reference against
a per-pixel loop, a shift a person can check by hand, and gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.model.correlation import (
    CORRELATION_METHODS,
    correlation,
    correlation_reference,
)


def _pixel_loop(f1: np.ndarray, f2: np.ndarray, max_displacement: int, stride: int) -> np.ndarray:
    """The definition, one pixel and one displacement at a time (FlowNet, Eq. 1, kernel 1)."""
    b, c, h, w = f1.shape
    disps = range(-max_displacement, max_displacement + 1, stride)
    n = len(disps)
    out = np.zeros((b, n * n, h, w))
    for bi in range(b):
        for i_row, d_row in enumerate(disps):
            for i_col, d_col in enumerate(disps):
                for y in range(h):
                    for x in range(w):
                        y2, x2 = y + d_row, x + d_col
                        if 0 <= y2 < h and 0 <= x2 < w:
                            out[bi, i_row * n + i_col, y, x] = (
                                f1[bi, :, y, x] @ f2[bi, :, y2, x2] / c
                            )
    return out


@pytest.mark.parametrize(
    ("shape", "max_displacement", "stride"),
    [((2, 3, 5, 7), 4, 2), ((1, 4, 6, 3), 3, 1), ((1, 2, 4, 5), 3, 3)],
)
def test_reference_matches_pixel_loop(shape, max_displacement, stride):
    f1, f2 = torch.randn(*shape, dtype=torch.float64), torch.randn(*shape, dtype=torch.float64)
    got = correlation_reference(f1, f2, max_displacement=max_displacement, stride=stride)
    want = _pixel_loop(f1.numpy(), f2.numpy(), max_displacement, stride)
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("method", sorted(CORRELATION_METHODS))
@pytest.mark.parametrize(
    ("shape", "max_displacement", "stride"),
    [
        ((1, 16, 12, 12), 20, 2),  # FlowNetC's setting, map smaller than the search range
        ((2, 8, 13, 9), 20, 2),  # odd, non-square
        ((1, 6, 25, 31), 20, 2),  # larger than the search range
        ((1, 5, 7, 11), 4, 1),
        ((3, 4, 10, 5), 6, 3),
        ((1, 3, 1, 1), 2, 2),
        ((1, 3, 6, 6), 0, 1),
    ],
)
def test_methods_match_reference(method, shape, max_displacement, stride):
    f1, f2 = torch.randn(*shape), torch.randn(*shape)
    want = correlation_reference(f1, f2, max_displacement=max_displacement, stride=stride)
    got = CORRELATION_METHODS[method](f1, f2, max_displacement=max_displacement, stride=stride)
    assert got.shape == want.shape
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


def test_default_is_flownetc_shape():
    f1, f2 = torch.randn(2, 8, 9, 14), torch.randn(2, 8, 9, 14)
    assert correlation(f1, f2).shape == (2, 441, 9, 14)


def test_known_shift_peaks_at_its_channel():
    # f2 is f1 moved by 4 rows down and 2 columns left; on a 21 x 21 grid of step 2 centred
    # at 0 that is (i_row, i_col) = (10 + 2, 10 - 1) -> channel 12 * 21 + 9 = 261.
    f1 = torch.randn(1, 32, 30, 30)
    f2 = torch.zeros_like(f1)
    f2[:, :, 4:, :-2] = f1[:, :, :-4, 2:]
    corr = correlation(f1, f2, max_displacement=20, stride=2)
    inner = corr[0, :, 5:20, 5:20]  # away from the borders the shift leaves empty
    assert torch.all(inner.argmax(dim=0) == 12 * 21 + 9)
    # Normalised by C: the peak is the channel mean of f1^2.
    torch.testing.assert_close(inner[261], (f1[0, :, 5:20, 5:20] ** 2).mean(dim=0))


def test_gradients_match_autograd_numerics():
    f1 = torch.randn(1, 2, 5, 4, dtype=torch.float64, requires_grad=True)
    f2 = torch.randn(1, 2, 5, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda a, b: correlation(a, b, max_displacement=4, stride=2), (f1, f2)
    )


def test_gradients_equal_reference_gradients():
    f1 = torch.randn(2, 4, 9, 7, requires_grad=True)
    f2 = torch.randn(2, 4, 9, 7, requires_grad=True)
    weight = torch.randn(2, 441, 9, 7)
    (correlation(f1, f2) * weight).sum().backward()
    g_fast = f1.grad.clone(), f2.grad.clone()
    f1.grad = f2.grad = None
    (correlation_reference(f1, f2) * weight).sum().backward()
    torch.testing.assert_close(g_fast[0], f1.grad, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(g_fast[1], f2.grad, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("fn", [correlation, correlation_reference])
def test_bad_inputs_name_the_shapes(fn):
    with pytest.raises(ValueError, match=r"\(1, 3, 4, 4\).*\(1, 3, 4, 5\)"):
        fn(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 5))
    with pytest.raises(ValueError, match="multiple"):
        fn(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 4), max_displacement=5, stride=2)


def test_cosine_correlation_ignores_the_feature_scale():
    """ModelConfig.corr_normalise: each channel is the cosine similarity of the features at
    that displacement, the same for features scaled by 1e-3 (what FlowNetC's mean of raw
    products is not)."""
    import torch

    from flowcore.model import ModelConfig, build_model

    cfg = ModelConfig(
        in_channels=3, width_mult=0.25, reduced_field=True, max_displacement=4, corr_normalise=True
    )
    corr = build_model(cfg).correlation_fn
    g = torch.Generator().manual_seed(0)
    f1 = torch.randn(1, 8, 6, 6, generator=g)
    f2 = torch.roll(f1, shifts=2, dims=-1)  # f2(x + 2) = f1(x): displacement (0, +2)
    out = corr(f1, f2)
    n = 2 * 4 // 2 + 1
    centre_row = n // 2
    at = centre_row * n + (n // 2 + 1)  # dy = 0, dx = +2 (stride 2: one step right)
    inner = (slice(None), slice(None), slice(1, 5), slice(0, 4))
    assert torch.allclose(out[:, at][inner[0], inner[2], inner[3]], torch.ones(1, 4, 4), atol=1e-5)
    assert float(out.abs().max()) <= 1.0 + 1e-5
    assert torch.allclose(corr(1e-3 * f1, 1e-3 * f2), out, atol=1e-5)
    raw = build_model(
        ModelConfig(in_channels=3, width_mult=0.25, reduced_field=True, max_displacement=4)
    ).correlation_fn
    assert float(raw(1e-3 * f1, 1e-3 * f2).abs().max()) < 1e-5  # FlowNetC's shrinks with it
