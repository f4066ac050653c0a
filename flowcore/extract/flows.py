"""Where the extraction's flow comes from: the network, the twin's ground truth, or DIS.

Every source gives a :class:`PairFlow`: ``flow_2_from_1`` (2, H, W) in cells at frame-1
cells and the (H, W) weights of the cells to explain.

- ``model``: the pipeline's answer for the pair (:attr:`PairResult.output_flow`: the
  network's flow, refined by object registration where the pipeline refines,
  :mod:`flowcore.refine`); weights = frame 1's occupancy (cells with a reflection: the
  only ones whose flow the data term constrains).
- ``gt``: :func:`rasterise_gt` of the pair (twin only); weights = its ``valid`` mask (cells
  whose points have a known next position; the occupied cells, in practice).
- ``dis``: the classical DIS optical flow baseline (flowcore.eval.baselines) on the
  ``max_height`` layers; weights = frame 1's occupancy.

With ``cells="obstacles"`` the weights keep only cells whose highest reflection is at
least ``OBSTACLE_MIN_HEIGHT_M`` above the ground (the ``max_height`` layer of frame 1's
grid): the ground's scan rings move with the sensor, so image-style flow (DIS) follows
them instead of the world there, and those cells would otherwise form large bogus
"objects" moving with the ego (docs/extract.md).

The app has its pair result cached already and uses :func:`flow_from_result` instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from flowcore.errors import FlowvizError
from flowcore.frame import Frame
from flowcore.grid import GridConfig, GridMap, compute_grid, normalise_layers
from flowcore.grid.gt import rasterise_gt
from flowcore.grid.spec import GridSpec

FlowSource = Literal["model", "gt", "dis"]
FLOW_SOURCES: tuple[str, ...] = ("model", "gt", "dis")
CellSelection = Literal["occupied", "obstacles"]
CELL_SELECTIONS: tuple[str, ...] = ("occupied", "obstacles")
OBSTACLE_MIN_HEIGHT_M = 0.3


@dataclass(frozen=True, eq=False)
class PairFlow:
    """flow_cells (2, H, W) float32 flow_2_from_1 in cells; weights (H, W) float32."""

    flow_cells: np.ndarray
    weights: np.ndarray
    source: str


def occupancy(grid: GridMap) -> np.ndarray:
    """(H, W) float32, 1 where the cell holds a reflection (the pipeline's occupancy)."""
    return (grid.layer("count") > 0).astype(np.float32)


def obstacle_cells(grid: GridMap, *, min_height_m: float = OBSTACLE_MIN_HEIGHT_M) -> np.ndarray:
    """(H, W) bool, cells whose highest reflection is >= ``min_height_m`` above ground."""
    return grid.layer("max_height") >= min_height_m


def select_cells(flow: PairFlow, grid_1: GridMap, cells: str) -> PairFlow:
    """``flow`` with its weights kept on ``cells`` ("occupied": all; "obstacles")."""
    if cells not in CELL_SELECTIONS:
        raise FlowvizError(f"unknown cell selection {cells!r}; choose {', '.join(CELL_SELECTIONS)}")
    if cells == "occupied":
        return flow
    w = (flow.weights * obstacle_cells(grid_1)).astype(np.float32)
    return PairFlow(flow.flow_cells, w, flow.source)


def _no_gt(frame_1: Frame, frame_2: Frame) -> FlowvizError:
    """The pair (frame_1, frame_2), i.e. frame ``frame_2.index``'s result, has no ground-truth
    flow. Worded for the CLI and the API alike (no flag names)."""
    return FlowvizError(
        f"flow source 'gt': the pair ({frame_1.index}, {frame_2.index}) has no ground truth "
        "(only the synthetic twin has it)"
    )


def gt_pair_flow(frame_1: Frame, frame_2: Frame, spec: GridSpec) -> PairFlow:
    if frame_1.gt is None:
        raise _no_gt(frame_1, frame_2)
    gt = rasterise_gt(frame_1, frame_2, spec)
    return PairFlow(gt.flow, gt.valid, "gt")


def dis_pair_flow(frame_1: Frame, frame_2: Frame, g1: GridMap, g2: GridMap, spec: GridSpec):
    from flowcore.eval.baselines import dis_flow  # lazily: OpenCV
    from flowcore.pipeline import PairInputs

    x1 = torch.from_numpy(normalise_layers(g1))[None]
    x2 = torch.from_numpy(normalise_layers(g2))[None]
    fw, _ = dis_flow(PairInputs(frame_1, frame_2, g1, g2, x1, x2, spec))
    return PairFlow(fw[0].numpy(), occupancy(g1), "dis")


def pair_flow(
    source: str,
    frame_1: Frame,
    frame_2: Frame,
    spec: GridSpec,
    *,
    pipeline=None,
    grid_config: GridConfig | None = None,
    cells: str = "occupied",
    frame_0: Frame | None = None,
) -> PairFlow:
    """The flow of the pair (frame_1 -> frame_2) from ``source`` on the grid ``spec``,
    weighted on ``cells`` (see the module docstring).

    ``pipeline`` (a :class:`~flowcore.pipeline.FlowPipeline` on the same spec) is needed
    for ``model`` only; ``frame_0``, the scan before ``frame_1`` (None: none), is what its
    refinement reads for slow walkers (:func:`flowcore.refine.refine_walkers`).
    """
    if source not in FLOW_SOURCES:
        raise FlowvizError(f"unknown flow source {source!r}; sources: {', '.join(FLOW_SOURCES)}")
    cfg = grid_config or (pipeline.grid_config if pipeline is not None else GridConfig())
    if source == "model":
        if pipeline is None:
            raise ValueError("flow source 'model' needs a pipeline")
        if pipeline.spec != spec:
            raise ValueError(f"pipeline grid {pipeline.spec} differs from {spec}")
        # the pipeline's answer: the network's flow, refined where the pipeline refines
        # (FlowPipeline.refine, flowcore.refine)
        r = pipeline.run(frame_1, frame_2, grid_0=pipeline.previous_grid(frame_0))
        flow = PairFlow(r.output_flow, r.occupancy_1.astype(np.float32), "model")
        return select_cells(flow, r.grid_1, cells)
    if source == "gt":
        flow = gt_pair_flow(frame_1, frame_2, spec)
        if cells == "occupied":
            return flow
        return select_cells(flow, compute_grid(frame_1.points_lidar, spec, config=cfg), cells)
    g1 = compute_grid(frame_1.points_lidar, spec, config=cfg)
    g2 = compute_grid(frame_2.points_lidar, spec, config=cfg)
    return select_cells(dis_pair_flow(frame_1, frame_2, g1, g2, spec), g1, cells)


def flow_from_result(
    source: str, result, frame_1: Frame, frame_2: Frame, *, cells: str = "occupied"
) -> PairFlow:
    """The same flows from a cached :class:`~flowcore.pipeline.PairResult` of the pair:
    its network flow and occupancy, its rasterised ground truth, or DIS on its grids."""
    if source == "model":
        flow = PairFlow(result.output_flow, result.occupancy_1.astype(np.float32), "model")
    elif source == "gt":
        if result.gt_flow is None or result.gt_valid is None:
            raise _no_gt(frame_1, frame_2)
        flow = PairFlow(result.gt_flow, result.gt_valid, "gt")
    elif source == "dis":
        flow = dis_pair_flow(frame_1, frame_2, result.grid_1, result.grid_2, result.spec)
    else:
        raise FlowvizError(f"unknown flow source {source!r}; sources: {', '.join(FLOW_SOURCES)}")
    return select_cells(flow, result.grid_1, cells)
