"""The fixed set of view names, their colouring for display and their colour bars.

A view is an array :meth:`flowcore.pipeline.PairResult.views` hands out, coloured by
:mod:`flowcore.viz` (flows as HSV with the one fixed scale, masks in grey, layers with
their fixed ranges). Nothing here recomputes a piece of the pipeline. Names are checked
against :data:`VIEW_NAMES` before anything is looked up, so a request can only ever name
one of these.

:func:`view_info` says what every view's colours mean (unit, range, ticks, what 0 and 1
of a mask mean) and names its colour bar (``GET /api/legend/{name}.png``): the flow's
colour wheel (hue = direction) and magnitude bar in metres per frame, one grey bar shared
by the masks, one bar per grid layer over its fixed display range
(:data:`flowcore.viz.LAYER_DISPLAY_RANGES`). The bars are drawn with the functions that
colour the views, so the two cannot disagree.
"""

from __future__ import annotations

import numpy as np

from flowcore.grid.layers import LAYER_NAMES
from flowcore.grid.spec import GridSpec
from flowcore.losses import LossConfig
from flowcore.pipeline import PairFlow, PairResult
from flowcore.viz import (
    FLOW_FULL_SCALE_CELLS,
    LAYER_DISPLAY_RANGES,
    encode_png,
    flow_legend,
    flow_to_rgb,
    layer_to_rgb,
    mask_to_rgb,
)

FLOW_VIEWS: tuple[str, ...] = (
    "scene_flow",
    "refined_flow",
    "motion_flow",
    "compensated_flow",
    "gt_flow",
)
MASK_VIEWS: tuple[str, ...] = ("occlusion_mask", "motion_mask", "spatial_mask")
LAYER_VIEWS: tuple[str, ...] = tuple(LAYER_NAMES)
VIEW_NAMES: frozenset[str] = frozenset(FLOW_VIEWS + MASK_VIEWS + LAYER_VIEWS)
# colour bars: the flow's wheel and magnitude bar, the masks' grey bar, one per grid layer
LEGENDS: frozenset[str] = frozenset({"flow", "flow_magnitude", "mask", *LAYER_NAMES})
BAR_PX = (256, 14)  # width, height of a colour bar PNG

# what 0 and 1 of each mask mean (1 = visible / static / smooth, DESIGN.md)
MASK_MEANING: dict[str, tuple[str, str, str]] = {
    "occlusion_mask": (
        "occluded or leaving the grid: not in the data term",
        "visible in frame 2: in the data term",
        "forward-backward consistency of the flows (m_data)",
    ),
    "motion_mask": (
        "moving: off the fitted rigid ego motion",
        "static: follows the fitted rigid ego motion",
        "m_motion = 1 - tanh(|residual|^2) of the rigid fit",
    ),
    "spatial_mask": (
        "flow edge: smoothness not enforced",
        "smooth: smoothness enforced",
        "m_spatial, from the motion mask's edges",
    ),
}
LAYER_UNITS: dict[str, tuple[str, str]] = {
    "count": ("reflections per cell", "log scale"),
    "min_height": ("m above ground", "lowest reflection"),
    "max_height": ("m above ground", "highest reflection"),
    "mean_intensity": ("reflectance 0..1", "mean intensity"),
    "shadow_height": ("m above ground", "height of the ray shadow"),
}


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


def _ticks(vmin: float, vmax: float, log: bool, n: int = 5) -> list[dict]:
    """Tick marks of a bar: ``pos`` in [0, 1] along it, ``value`` in the view's unit."""
    if log:
        top = np.log1p(vmax)
        values = [0.0] + [float(2**k) for k in range(int(np.log2(vmax)) + 1) if 2**k <= vmax]
        values = [v for k, v in enumerate(values) if k % 2 == 0 or v == vmax]
        if values[-1] != vmax:
            values.append(float(vmax))
        return [{"pos": float(np.log1p(v) / top), "value": v} for v in values]
    raw = (vmax - vmin) / (n - 1)
    mag = 10.0 ** np.floor(np.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw * 0.999), default=raw)
    inner = np.arange(np.ceil(vmin / step) * step, vmax + 1e-9, step)
    span = vmax - vmin
    # the ends always; inner round values unless crowding an end (within 8 % of the bar)
    inner = [v for v in inner if min(v - vmin, vmax - v) > 0.08 * span]
    vals = sorted({round(float(v), 4) + 0.0 for v in (vmin, *inner, vmax)})
    return [{"pos": float((v - vmin) / (vmax - vmin)), "value": v} for v in vals]


def view_info(spec: GridSpec, loss_config: LossConfig) -> dict[str, dict]:
    """Per view name: its kind (flow / mask / layer), the colour bar to show with it
    (``legend``), its unit, value range and ticks, and for masks what 0 and 1 mean;
    ``note`` where the view carries no information under ``loss_config`` (the
    occlusion mask with occlusion off); ``analysis``: whether it waits for the pair's
    analysis (the scene flow and the grid layers do not: :func:`render_flow_view`)."""
    full_m = FLOW_FULL_SCALE_CELLS * spec.cell_m
    out: dict[str, dict] = {}
    captions = {
        "scene_flow": "scene flow f(2<-1): the network's estimate",
        "refined_flow": "refined flow: static cells on the ego motion, movers registered "
        "(flowcore.refine; the scene flow where refinement is off)",
        "motion_flow": "motion flow: the fitted rigid ego motion",
        "compensated_flow": "compensated flow: refined minus ego flow (movers stand out)",
        "gt_flow": "ground-truth flow (twin)",
    }
    for name in FLOW_VIEWS:
        out[name] = {
            "kind": "flow",
            "caption": captions[name],
            "legend": "flow_magnitude",
            "wheel": "flow",
            "unit": "m/frame",
            "min": 0.0,
            "max": round(full_m, 4),
            "ticks": _ticks(0.0, full_m, False),
            "direction": "hue = direction on the page (red = right, i.e. -y; chartreuse = "
            "down, i.e. backwards), value = magnitude; longer vectors saturate",
        }
    for name in MASK_VIEWS:
        zero, one, what = MASK_MEANING[name]
        out[name] = {
            "kind": "mask",
            "caption": what,
            "legend": "mask",
            "unit": "mask value",
            "min": 0.0,
            "max": 1.0,
            "ticks": _ticks(0.0, 1.0, False, 3),
            "zero": zero,
            "one": one,
        }
    if not loss_config.use_occlusion:
        edge = (
            "; cells whose flow leaves the grid are 0 (border 'mask')"
            if loss_config.border == "mask"
            else ""
        )
        out["occlusion_mask"]["note"] = (
            "occlusion is off (use_occlusion = false, the default): the data term uses "
            f"every cell, so this mask is 1 everywhere{edge}"
        )
    for name in LAYER_VIEWS:
        vmin, vmax, log = LAYER_DISPLAY_RANGES.get(name, (0.0, 1.0, False))
        unit, what = LAYER_UNITS.get(name, ("", name))
        out[name] = {
            "kind": "layer",
            "caption": f"{name.replace('_', ' ')} of frame i ({what})",
            "legend": name,
            "unit": unit,
            "min": vmin,
            "max": vmax,
            "log": log,
            "ticks": _ticks(vmin, vmax, log),
        }
    for name, info in out.items():  # what the page may ask for before the pair's analysis
        info["analysis"] = not (name in FLOW_ONLY_VIEWS or name in LAYER_VIEWS)
    return out


def _bar(name: str) -> np.ndarray:
    """(BAR_PX[1], BAR_PX[0], 3) uint8: the colours of ``name``'s views from min to max."""
    w, h = BAR_PX
    t = np.linspace(0.0, 1.0, w, dtype=np.float32)
    if name == "flow_magnitude":
        # vectors pointing right (hue 0), 0 .. full scale: what value = magnitude looks like
        flow = np.stack([t * np.float32(FLOW_FULL_SCALE_CELLS), np.zeros_like(t)])[:, None, :]
        row = flow_to_rgb(flow)[0]
    elif name == "mask":
        row = mask_to_rgb(t[None, :])[0]
    else:
        vmin, vmax, log = LAYER_DISPLAY_RANGES.get(name, (0.0, 1.0, False))
        if log:
            values = np.expm1(t * np.log1p(vmax))
        else:
            values = vmin + t * (vmax - vmin)
        row = layer_to_rgb(values[None, :], name)[0]
    return np.ascontiguousarray(np.broadcast_to(row[None], (h, w, 3)))


# views a pair's flow alone gives (PairFlow, before the analysis): the first image of a frame
FLOW_ONLY_VIEWS: frozenset[str] = frozenset({"scene_flow"})


def render_flow_view(flow: PairFlow, name: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB of ``scene_flow`` or a grid layer of frame 2 from the pair's flow
    (no analysis needed); the same pixels :func:`render_view` gives for them."""
    if name in FLOW_ONLY_VIEWS:
        return flow_to_rgb(flow.flow_fw)
    return render_layer(flow.grid_2, name)


def legend_png(name: str, *, size: int = 128) -> bytes:
    """PNG of legend ``name``: the flow colour wheel (``flow``, ``size`` pixels) or a colour
    bar (:data:`BAR_PX`) of a view kind."""
    if name not in LEGENDS:
        raise ValueError(f"unknown legend {name!r}")
    if name == "flow":
        return encode_png(flow_legend(size))
    return encode_png(_bar(name))


def viewer_point_legend() -> dict[str, dict]:
    """The viewer's point colourings, for the page's legend: colour (``#rrggbb``) and
    meaning of each class of point ("motion mask": the pair's motion mask at the point's
    cell; "height": the scan's z in the lidar frame)."""
    from app.viewer.geometry import HEIGHT_RANGE_M, MOVING_RGB, OUTSIDE_RGB, STATIC_RGB

    def hexrgb(rgb) -> str:
        return "#{:02x}{:02x}{:02x}".format(*(int(v) for v in rgb))

    return {
        "motion mask": {
            "classes": [
                {"colour": hexrgb(MOVING_RGB), "label": "moving: motion mask < 0.5 at its cell"},
                {"colour": hexrgb(STATIC_RGB), "label": "static: motion mask >= 0.5"},
                {"colour": hexrgb(OUTSIDE_RGB), "label": "off the grid (no mask there)"},
            ]
        },
        "height": {
            "cmap": "turbo",
            "unit": "m, lidar z (road at about -1.73)",
            "min": HEIGHT_RANGE_M[0],
            "max": HEIGHT_RANGE_M[1],
        },
    }
