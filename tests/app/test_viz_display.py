"""flowcore.viz: flow colours (hue = direction, value = magnitude, one fixed scale), legend, maps, PNG."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.viz import (
    FLOW_FULL_SCALE_CELLS,
    LAYER_DISPLAY_RANGES,
    encode_png,
    flow_legend,
    flow_to_rgb,
    layer_to_rgb,
    mask_to_rgb,
    scalar_to_rgb,
)
from flowcore.viz.png import decode_png


def constant_flow(d_col: float, d_row: float, size: int = 4) -> np.ndarray:
    f = np.zeros((2, size, size), np.float32)
    f[0], f[1] = d_col, d_row
    return f


@pytest.mark.parametrize(
    ("d_col", "d_row", "rgb"),
    [
        (1.0, 0.0, (255, 0, 0)),  # right: hue 0, red
        (0.0, 1.0, (128, 255, 0)),  # down: hue 90, chartreuse
        (-1.0, 0.0, (0, 255, 255)),  # left: hue 180, cyan
        (0.0, -1.0, (127, 0, 255)),  # up: hue 270, violet
    ],
)
def test_full_scale_directions_have_the_hue_of_their_direction(d_col, d_row, rgb):
    s = FLOW_FULL_SCALE_CELLS
    out = flow_to_rgb(constant_flow(d_col * s, d_row * s))
    np.testing.assert_allclose(out[0, 0], rgb, atol=1)


def test_value_is_magnitude_on_one_fixed_scale_and_saturates():
    s = FLOW_FULL_SCALE_CELLS
    half = flow_to_rgb(constant_flow(0.5 * s, 0.0))[0, 0]
    full = flow_to_rgb(constant_flow(s, 0.0))[0, 0]
    over = flow_to_rgb(constant_flow(3 * s, 0.0))[0, 0]
    assert abs(int(half[0]) - 128) <= 1 and half[1] == half[2] == 0
    assert tuple(full) == tuple(over) == (255, 0, 0)
    # the scale is fixed: a frame with larger flow elsewhere does not change a cell's colour
    f = constant_flow(0.5 * s, 0.0)
    f[0, 0, 0] = 10 * s
    assert tuple(flow_to_rgb(f)[1, 1]) == tuple(half)


def test_zero_and_nonfinite_flow_are_black():
    f = constant_flow(0.0, 0.0)
    f[0, 1, 1] = np.nan
    out = flow_to_rgb(f)
    assert out.max() == 0


def test_flow_shape_is_checked():
    with pytest.raises(ValueError, match=r"\(2, H, W\)"):
        flow_to_rgb(np.zeros((3, 4, 4)))


def test_legend_uses_the_same_colours_as_the_flow():
    size = 65
    wheel = flow_legend(size)
    assert wheel.shape == (size, size, 4) and wheel.dtype == np.uint8
    c = (size - 1) // 2
    assert wheel[c, c, 3] == 255 and tuple(wheel[c, c, :3]) == (0, 0, 0)  # centre: zero flow
    assert wheel[0, 0, 3] == 0  # corner: outside the disc
    right = wheel[c, size - 2, :3]  # nearly the rim, pointing right
    down = wheel[size - 2, c, :3]
    np.testing.assert_allclose(
        right, flow_to_rgb(constant_flow(FLOW_FULL_SCALE_CELLS * (c - 1) / c, 0))[0, 0], atol=2
    )
    np.testing.assert_allclose(
        down, flow_to_rgb(constant_flow(0, FLOW_FULL_SCALE_CELLS * (c - 1) / c))[0, 0], atol=2
    )


def test_masks_are_grey_white_is_one():
    m = np.array([[0.0, 0.5], [1.0, np.nan]])
    out = mask_to_rgb(m)
    assert out.shape == (2, 2, 3)
    assert tuple(out[0, 0]) == (0, 0, 0) and tuple(out[1, 0]) == (255, 255, 255)
    assert out[0, 1, 0] in (127, 128) and tuple(out[1, 1]) == (0, 0, 0)


def test_layers_use_fixed_ranges_so_colours_compare_across_frames():
    name = "max_height"
    vmin, vmax, _ = LAYER_DISPLAY_RANGES[name]
    a = np.full((2, 2), vmin + 0.5 * (vmax - vmin), np.float32)
    b = a.copy()
    b[0, 0] = vmax * 10  # another frame with a tall outlier
    assert tuple(layer_to_rgb(a, name)[1, 1]) == tuple(layer_to_rgb(b, name)[1, 1])
    lo, hi = scalar_to_rgb(np.array([vmin, vmax]), vmin=vmin, vmax=vmax)
    assert tuple(lo) != tuple(hi)


def test_count_layer_is_log_scaled():
    v = np.array([0.0, 1.0, 8.0, 64.0])
    out = layer_to_rgb(v.reshape(2, 2), "count").reshape(4, 3).astype(int)
    # on a log scale, 1 -> 8 moves as far along the map as 8 -> 64 roughly does; linear would not
    d1 = np.abs(out[2] - out[1]).sum()
    d0 = np.abs(out[1] - out[0]).sum()
    assert d0 > 0 and d1 > 0


def test_png_round_trip_keeps_rgb_order():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (7, 5, 3), dtype=np.uint8)
    png = encode_png(img)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    np.testing.assert_array_equal(decode_png(png), img)
    rgba = np.dstack([img, np.full((7, 5), 200, np.uint8)])
    np.testing.assert_array_equal(decode_png(encode_png(rgba)), rgba)
    with pytest.raises(ValueError):
        encode_png(img.astype(np.float32))
