"""Raw metric grid layers -> the network's input scale (the one place this is decided).

:class:`~flowcore.grid.layers.GridMap` keeps counts, metres and reflectances as they are;
the network wants inputs of order 1 with "no data" at 0. Per layer (``NormaliseConfig``):

=================  ===============================================================
count              ``log1p(count) / log1p(count_ref)``: 0 empty, 1 at 32 points
min_height         ``clip(h / height_scale_m, -1, 1)``; 0 where empty
max_height         as min_height
mean_intensity     unchanged (KITTI reflectance is already 0..1)
shadow_height      ``observed * clip(1 - h / shadow_scale_m, 0, 1)``: 1 = seen free down
                   to the ground, falling with the lowest ray's height, 0 = never seen
=================  ===============================================================

The shadow's encoding is flipped from the raw layer so that "unobserved" (0) sits at the
far end from "seen down to the ground" (1); in the raw layer both are 0 m.
"""

from __future__ import annotations

import numpy as np

from flowcore.grid.config import NormaliseConfig
from flowcore.grid.layers import LAYER_NAMES, GridMap


def normalise_layers(grid: GridMap, *, config: NormaliseConfig = NormaliseConfig()) -> np.ndarray:
    """(C, H, W) float32 network input from a grid map, in ``grid.layer_names`` order.

    Raises:
        ValueError: the grid does not carry the five layers of :data:`LAYER_NAMES`.
    """
    if tuple(grid.layer_names) != LAYER_NAMES:
        raise ValueError(f"expected layers {LAYER_NAMES}, got {grid.layer_names}")
    count, min_h, max_h, intensity, shadow = grid.layers
    out = np.empty_like(grid.layers, dtype=np.float32)
    np.log1p(count, out=out[0])
    out[0] *= np.float32(1.0 / np.log1p(config.count_ref))
    np.clip(min_h / np.float32(config.height_scale_m), -1.0, 1.0, out=out[1])
    np.clip(max_h / np.float32(config.height_scale_m), -1.0, 1.0, out=out[2])
    out[3] = intensity
    np.clip(1.0 - shadow / np.float32(config.shadow_scale_m), 0.0, 1.0, out=out[4])
    out[4] *= grid.observed
    return out
