"""Scalars, masks and grid layers -> RGB for display.

Masks are in [0, 1] with 1 = valid / static / visible (DESIGN.md): they are shown in grey,
white = 1, black = 0, so the interesting cells (moving, occluded, flow edges) are the dark
ones on every mask alike.

Grid layers are shown with viridis over a FIXED range per layer name
(:data:`LAYER_DISPLAY_RANGES`), like the flow's fixed scale, so a colour means the same
height or count on every frame. ``count`` is shown on a log scale because a cell next to
the sensor holds hundreds of reflections and one at 30 m a handful.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

# name -> (vmin, vmax, log). Units as in flowcore.grid.layers: counts, metres above ground, 0..1.
LAYER_DISPLAY_RANGES: dict[str, tuple[float, float, bool]] = {
    "count": (0.0, 64.0, True),
    "min_height": (-0.5, 3.0, False),
    "max_height": (-0.5, 3.0, False),
    "mean_intensity": (0.0, 1.0, False),
    "shadow_height": (0.0, 3.0, False),
}

_CV2_MAPS = {
    "viridis": cv2.COLORMAP_VIRIDIS,
    "turbo": cv2.COLORMAP_TURBO,
    "magma": cv2.COLORMAP_MAGMA,
}


def scalar_to_rgb(
    values: np.ndarray, *, vmin: float, vmax: float, cmap: str = "viridis", log: bool = False
) -> np.ndarray:
    """(...,) scalars -> (..., 3) uint8 RGB with ``cmap`` over [vmin, vmax] (clipped).

    ``log`` maps through log1p (``vmin`` must then be >= 0). Non-finite values are black.
    """
    if cmap not in _CV2_MAPS:
        raise ValueError(f"unknown colour map {cmap!r}; known: {sorted(_CV2_MAPS)}")
    if not vmax > vmin:
        raise ValueError(f"need vmax > vmin, got {vmin}, {vmax}")
    v = np.asarray(values, dtype=np.float32)
    finite = np.isfinite(v)
    v = np.where(finite, v, vmin)
    lo, hi = np.float32(vmin), np.float32(vmax)
    if log:
        if vmin < 0:
            raise ValueError(f"log scale needs vmin >= 0, got {vmin}")
        v, lo, hi = np.log1p(np.maximum(v, 0.0)), np.log1p(lo), np.log1p(hi)
    t = np.clip((v - lo) / (hi - lo), 0.0, 1.0)
    idx = (t * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)
    rgb = _lut(cmap)[idx]
    rgb[~finite] = 0
    return rgb


@lru_cache(maxsize=8)
def _lut(cmap: str) -> np.ndarray:
    """(256, 3) uint8 RGB table of a cv2 colour map (cv2 gives BGR)."""
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(256, 1), _CV2_MAPS[cmap])[
        :, 0, ::-1
    ]
    lut = np.ascontiguousarray(lut)
    lut.flags.writeable = False
    return lut


def mask_to_rgb(mask: np.ndarray) -> np.ndarray:
    """(H, W) mask in [0, 1] -> (H, W, 3) uint8 grey, white = 1 (valid / static / visible)."""
    m = np.asarray(mask, dtype=np.float32)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W), got {m.shape}")
    g = (np.clip(np.nan_to_num(m, nan=0.0), 0.0, 1.0) * np.float32(255.0) + np.float32(0.5)).astype(
        np.uint8
    )
    return np.ascontiguousarray(np.broadcast_to(g[..., None], (*g.shape, 3)))


def layer_to_rgb(layer: np.ndarray, name: str) -> np.ndarray:
    """(H, W) grid layer -> (H, W, 3) uint8 with the layer's fixed display range.

    A layer name without a fixed range (a layer added to the grid later) is shown over its
    own finite min..max, and is then not comparable across frames.
    """
    arr = np.asarray(layer)
    if arr.ndim != 2:
        raise ValueError(f"layer {name!r} must be (H, W), got {arr.shape}")
    if name in LAYER_DISPLAY_RANGES:
        vmin, vmax, log = LAYER_DISPLAY_RANGES[name]
    else:
        finite = arr[np.isfinite(arr)]
        vmin = float(finite.min()) if finite.size else 0.0
        vmax = float(finite.max()) if finite.size else 1.0
        vmax = vmax if vmax > vmin else vmin + 1.0
        log = False
    return scalar_to_rgb(arr, vmin=vmin, vmax=vmax, log=log)
