"""normalise_layers' encoding and the layer images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flowcore.conventions import LIDAR_HEIGHT_M
from flowcore.grid import (
    GridConfig,
    GridMap,
    GridSpec,
    GroundConfig,
    NormaliseConfig,
    compute_grid,
    normalise_layers,
)
from flowcore.grid.render import (
    LAYER_STYLES,
    encode_png,
    layer_to_rgb,
    render_layer,
    save_layer_pngs,
)

SPEC = GridSpec(extent_m=6.0, cell_m=0.15)  # 40 x 40
FLAT = GridConfig(ground=GroundConfig(method="flat"))


def _grid() -> GridMap:
    pts = np.array(
        [[2.0, 0.01, -LIDAR_HEIGHT_M + 0.3, 0.4]] * 31 + [[-1.0, 1.0, -LIDAR_HEIGHT_M + 6.0, 0.9]],
        np.float32,
    )
    return compute_grid(pts, SPEC, config=FLAT)


def test_normalise_layers_by_hand():
    grid = _grid()
    out = normalise_layers(grid)
    assert out.shape == grid.layers.shape and out.dtype == np.float32
    r, c, _ = SPEC.xy_to_index(np.array([[2.0, 0.01], [-1.0, 1.0]]))
    (r1, r2), (c1, c2) = r, c
    # 31 points: log1p(31) / log1p(32)
    assert out[0, r1, c1] == pytest.approx(np.log1p(31) / np.log1p(32), rel=1e-6)
    assert out[1, r1, c1] == pytest.approx(0.1, abs=1e-5)  # 0.3 m / 3 m
    assert out[2, r2, c2] == 1.0  # 6 m clipped at 3 m
    assert out[3, r2, c2] == pytest.approx(0.9, abs=1e-6)
    # empty, unobserved cells are 0 in every layer
    assert not out[:, ~grid.observed & (grid.layer("count") == 0)].any()
    # shadow: observed cells are 1 - h / 3, clipped
    obs = grid.observed
    expected = np.clip(1 - grid.layer("shadow_height")[obs] / 3.0, 0, 1)
    np.testing.assert_allclose(out[4, obs], expected, atol=1e-6)
    assert out[4, r1, c1] > 0.9  # the reflection cell is seen down to about the ground


def test_normalise_config_changes_scales_and_rejects_nonsense():
    grid = _grid()
    out = normalise_layers(grid, config=NormaliseConfig(count_ref=31.0, height_scale_m=0.3))
    r, c, _ = SPEC.xy_to_index(np.array([[2.0, 0.01]]))
    assert out[0, r[0], c[0]] == pytest.approx(1.0)
    assert out[1, r[0], c[0]] == pytest.approx(1.0, abs=1e-4)
    with pytest.raises(ValueError):
        NormaliseConfig(count_ref=0)


def test_normalise_rejects_foreign_layer_sets():
    grid = _grid()
    other = GridMap(
        grid.layers[:2], ("count", "min_height"), grid.observed, grid.ground_z_lidar, SPEC
    )
    with pytest.raises(ValueError, match="expected layers"):
        normalise_layers(other)


def test_gridmap_checks_shapes():
    grid = _grid()
    with pytest.raises(ValueError, match=r"\(5, 40, 39\)"):
        GridMap(grid.layers[:, :, :39], grid.layer_names, grid.observed, grid.ground_z_lidar, SPEC)


def test_render_every_layer_black_where_no_data(tmp_path):
    grid = _grid()
    for name in grid.layer_names:
        rgb = render_layer(grid, name)
        assert rgb.shape == (40, 40, 3) and rgb.dtype == np.uint8
        has = grid.observed if name == "shadow_height" else grid.layer("count") > 0
        assert not rgb[~has].any()
        assert (rgb[has].max(axis=1) > 0).all()  # data is never drawn black
    paths = save_layer_pngs(grid, tmp_path / "layers")
    assert [p.name for p in paths] == [f"{n}.png" for n in grid.layer_names]
    back = cv2.imread(str(paths[0]), cv2.IMREAD_COLOR)[..., ::-1]
    np.testing.assert_array_equal(back, render_layer(grid, "count"))


def test_layer_to_rgb_uses_the_fixed_range():
    style = LAYER_STYLES["max_height"]
    v = np.array([[style.vmin - 5, style.vmax + 5, (style.vmin + style.vmax) / 2]], np.float32)
    rgb = layer_to_rgb(v, np.ones_like(v, bool), style)
    lo = layer_to_rgb(np.full((1, 1), style.vmin, np.float32), np.ones((1, 1), bool), style)
    hi = layer_to_rgb(np.full((1, 1), style.vmax, np.float32), np.ones((1, 1), bool), style)
    np.testing.assert_array_equal(rgb[0, 0], lo[0, 0])
    np.testing.assert_array_equal(rgb[0, 1], hi[0, 0])
    with pytest.raises(ValueError):
        layer_to_rgb(v, np.ones((2, 2), bool), style)
    with pytest.raises(ValueError):
        encode_png(np.zeros((4, 4), np.uint8))
