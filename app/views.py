"""The fixed set of view names and their colouring for display.

A view is an array :meth:`flowcore.pipeline.PairResult.views` hands out, coloured by
:mod:`flowcore.viz` (flows as HSV with the one fixed scale, masks in grey, layers with
their fixed ranges). Nothing here recomputes a piece of the pipeline. Names are checked
against :data:`VIEW_NAMES` before anything is looked up, so a request can only ever name
one of these.
"""

from __future__ import annotations

import numpy as np

from flowcore.grid.layers import LAYER_NAMES
from flowcore.pipeline import PairFlow, PairResult
from flowcore.viz import encode_png, flow_legend, flow_to_rgb, layer_to_rgb, mask_to_rgb

FLOW_VIEWS: tuple[str, ...] = ("scene_flow", "motion_flow", "compensated_flow", "gt_flow")
MASK_VIEWS: tuple[str, ...] = ("occlusion_mask", "motion_mask", "spatial_mask")
LAYER_VIEWS: tuple[str, ...] = tuple(LAYER_NAMES)
VIEW_NAMES: frozenset[str] = frozenset(FLOW_VIEWS + MASK_VIEWS + LAYER_VIEWS)
LEGENDS: frozenset[str] = frozenset({"flow"})


class ViewUnavailable(LookupError):
    """A known view name that this result has no data for (``gt_flow`` off the twin)."""


def available_views(result: PairResult) -> list[str]:
    """The view names of ``result`` in display order (flows, masks, layers)."""
    have = result.views()
    order = FLOW_VIEWS + MASK_VIEWS + tuple(result.grid_2.layer_names)
    return [n for n in order if n in have]


def render_layer(grid, name: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB of grid layer ``name`` of one frame's GridMap: what the layer
    views of a pair show for its current frame, and all frame 0 (which has no pair) can show."""
    if name not in grid.layer_names:
        raise ViewUnavailable(f"view {name!r} is not a grid layer")
    return layer_to_rgb(grid.layers[list(grid.layer_names).index(name)], name)


def render_view(result: PairResult, name: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB of view ``name`` (a member of :data:`VIEW_NAMES`)."""
    if name not in VIEW_NAMES:
        raise ValueError(f"unknown view {name!r}")
    arrays = result.views()
    if name not in arrays:
        raise ViewUnavailable(f"view {name!r} is not available for this frame")
    arr = arrays[name]
    if name in FLOW_VIEWS:
        return flow_to_rgb(arr)
    if name in MASK_VIEWS:
        return mask_to_rgb(arr)
    return layer_to_rgb(arr, name)


# views a pair's flow alone gives (PairFlow, before the analysis): the first image of a frame
FLOW_ONLY_VIEWS: frozenset[str] = frozenset({"scene_flow"})


def render_flow_view(flow: PairFlow, name: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB of ``scene_flow`` or a grid layer of frame 2 from the pair's flow
    (no analysis needed); the same pixels :func:`render_view` gives for them."""
    if name in FLOW_ONLY_VIEWS:
        return flow_to_rgb(flow.flow_fw)
    return render_layer(flow.grid_2, name)


def legend_png(name: str, *, size: int = 128) -> bytes:
    if name not in LEGENDS:
        raise ValueError(f"unknown legend {name!r}")
    return encode_png(flow_legend(size))
