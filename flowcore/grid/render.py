"""Grid layers as colour images (the app's layer views, docs/grid_layers/*.png).

Each layer has one fixed value range and colour map, shared by all frames, so that images
of different frames compare. Cells without data (empty for the reflection layers,
unobserved for the shadow) are black; every colour map used starts above black.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from flowcore.grid.layers import GridMap


@dataclass(frozen=True)
class LayerStyle:
    """Display of one layer.

    Attributes:
        vmin, vmax: value range mapped onto the colour map (after ``log1p`` if ``log``).
        colormap: an OpenCV colour map id (``cv2.COLORMAP_*``).
        log: show ``log1p(value)`` (for counts).
    """

    vmin: float
    vmax: float
    colormap: int
    log: bool = False


LAYER_STYLES: dict[str, LayerStyle] = {
    "count": LayerStyle(0.0, float(np.log1p(64.0)), cv2.COLORMAP_INFERNO, log=True),
    "min_height": LayerStyle(-0.3, 2.5, cv2.COLORMAP_VIRIDIS),
    "max_height": LayerStyle(-0.3, 2.5, cv2.COLORMAP_VIRIDIS),
    "mean_intensity": LayerStyle(0.0, 0.6, cv2.COLORMAP_BONE),
    "shadow_height": LayerStyle(0.0, 2.5, cv2.COLORMAP_CIVIDIS),
}

# the darkest entry used: keeps a valid minimum visibly apart from the black of no data
_LOWEST = 40


def layer_to_rgb(values: np.ndarray, has_data: np.ndarray, style: LayerStyle) -> np.ndarray:
    """(H, W) values and (H, W) bool data mask -> (H, W, 3) uint8 RGB, black where no data."""
    if values.ndim != 2 or has_data.shape != values.shape:
        raise ValueError(
            f"expected (H, W) values and mask, got {values.shape} and {has_data.shape}"
        )
    v = np.log1p(np.maximum(values, 0.0)) if style.log else values
    t = np.clip((v - style.vmin) / (style.vmax - style.vmin), 0.0, 1.0)
    index = (_LOWEST + t * (255 - _LOWEST)).astype(np.uint8)
    bgr = cv2.applyColorMap(index, style.colormap)
    bgr[~has_data] = 0
    return np.ascontiguousarray(bgr[..., ::-1])


def render_layer(grid: GridMap, name: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of layer ``name`` in its :data:`LAYER_STYLES` style."""
    values = grid.layer(name)
    has_data = grid.observed if name == "shadow_height" else grid.layer("count") > 0
    return layer_to_rgb(values, has_data, LAYER_STYLES[name])


def encode_png(rgb: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB -> PNG file bytes."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def save_layer_pngs(grid: GridMap, out_dir: str | Path) -> list[Path]:
    """Write ``<out_dir>/<layer name>.png`` for every layer; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in grid.layer_names:
        path = out / f"{name}.png"
        path.write_bytes(encode_png(render_layer(grid, name)))
        paths.append(path)
    return paths
