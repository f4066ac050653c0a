"""Pure-numpy display helpers: flow colours, a colour-wheel legend, colour maps, PNG bytes.

Usable without the web stack (the app, the examples and ``docs/`` figures share them). Flow
colours follow DESIGN.md: hue = direction, value = magnitude, saturation 1, with ONE fixed
magnitude scale (:data:`FLOW_FULL_SCALE_CELLS`) for every frame and every flow view, so a
colour means the same displacement everywhere.
"""

from flowcore.viz.colormap import LAYER_DISPLAY_RANGES, layer_to_rgb, mask_to_rgb, scalar_to_rgb
from flowcore.viz.flow_colour import FLOW_FULL_SCALE_CELLS, flow_to_rgb
from flowcore.viz.legend import flow_legend
from flowcore.viz.png import encode_png

__all__ = [
    "FLOW_FULL_SCALE_CELLS",
    "LAYER_DISPLAY_RANGES",
    "encode_png",
    "flow_legend",
    "flow_to_rgb",
    "layer_to_rgb",
    "mask_to_rgb",
    "scalar_to_rgb",
]
