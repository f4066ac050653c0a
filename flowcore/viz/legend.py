"""The colour-wheel legend of :func:`flowcore.viz.flow_colour.flow_to_rgb`.

Pixel (row, col) of the wheel shows the colour of the flow vector pointing from the centre
to that pixel, scaled so that the wheel's rim is the full-scale magnitude. Outside the disc
the legend is transparent (RGBA) so it sits on any background.
"""

from __future__ import annotations

import numpy as np

from flowcore.viz.flow_colour import FLOW_FULL_SCALE_CELLS, flow_to_rgb


def flow_legend(size: int = 128, *, full_scale_cells: float = FLOW_FULL_SCALE_CELLS) -> np.ndarray:
    """(size, size, 4) uint8 RGBA colour wheel; the rim is ``full_scale_cells``."""
    if size < 8:
        raise ValueError(f"legend size must be at least 8 pixels, got {size}")
    centre = (size - 1) / 2.0
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float32)
    d_col = (cols - centre) / centre
    d_row = (rows - centre) / centre
    flow = np.stack([d_col, d_row]) * np.float32(full_scale_cells)
    rgb = flow_to_rgb(flow, full_scale_cells=full_scale_cells)
    alpha = np.where(np.hypot(d_col, d_row) <= 1.0, 255, 0).astype(np.uint8)
    return np.dstack([rgb, alpha])
