"""Flow methods to compare the network against, all scored by the same pipeline analysis.

Each is a :data:`flowcore.pipeline.FlowFn`: ``PairInputs -> (flow_2_from_1, flow_1_from_2)``,
(1, 2, H, W) in cells. The rigid fit, masks, odometry and box propagation downstream are
the pipeline's, so a row differs from the model's only in where the flow came from.

- ``zero``: no motion at all (odometry stays put, boxes do not move).
- ``dis`` / ``farneback``: OpenCV dense optical flow on one grid layer rendered to 8 bit.
  The layer is ``max_height`` (heights 0..3 m -> 0..255), the most structured layer for
  image flow; both directions are computed.
- ``gt_flow``: the twin's rasterised ground-truth scene flow on observed cells and the true
  ego-motion flow elsewhere (the upper bound; needs ground truth).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from flowcore.conventions import invert_se3
from flowcore.grid.gt import ego_flow_cells, rasterise_gt
from flowcore.pipeline import PairInputs

MAX_HEIGHT_RANGE_M = 3.0


def zero_flow(inputs: PairInputs) -> tuple[torch.Tensor, torch.Tensor]:
    z = torch.zeros((1, 2, *inputs.spec.shape))
    return z, z.clone()


def layer_image_u8(
    grid, name: str = "max_height", *, range_m: float = MAX_HEIGHT_RANGE_M
) -> np.ndarray:
    """(H, W) uint8 image of one grid layer for OpenCV flow; empty cells are 0."""
    layer = grid.layers[list(grid.layer_names).index(name)]
    return np.clip(layer / range_m * 255.0, 0, 255).astype(np.uint8)


def farneback_u8(image_1: np.ndarray, image_2: np.ndarray) -> np.ndarray:
    """OpenCV Farneback flow (H, W, 2) of two (H, W) uint8 images, the baseline's settings."""
    return cv2.calcOpticalFlowFarneback(image_1, image_2, None, 0.5, 4, 21, 5, 7, 1.5, 0)


_DIS = None


def dis_u8(image_1: np.ndarray, image_2: np.ndarray) -> np.ndarray:
    """OpenCV DIS flow (H, W, 2), preset MEDIUM, of two (H, W) uint8 images."""
    global _DIS
    if _DIS is None:
        _DIS = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    return _DIS.calc(image_1, image_2, None)


CV_FLOWS = {"farneback": farneback_u8, "dis": dis_u8}


def _cv_pair(flow_fn, inputs: PairInputs) -> tuple[torch.Tensor, torch.Tensor]:
    i1, i2 = layer_image_u8(inputs.grid_1), layer_image_u8(inputs.grid_2)
    # OpenCV's flow (H, W, 2) holds (dx along columns, dy along rows) with i1(x) ~ i2(x + f):
    # exactly flow_2_from_1 in our channel order.
    fw = flow_fn(i1, i2)
    bw = flow_fn(i2, i1)
    to_t = lambda f: torch.from_numpy(np.ascontiguousarray(f.transpose(2, 0, 1)))[None].float()  # noqa: E731
    return to_t(fw), to_t(bw)


def dis_flow(inputs: PairInputs) -> tuple[torch.Tensor, torch.Tensor]:
    return _cv_pair(dis_u8, inputs)


def farneback_flow(inputs: PairInputs) -> tuple[torch.Tensor, torch.Tensor]:
    return _cv_pair(farneback_u8, inputs)


def gt_flow(inputs: PairInputs) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground-truth forward flow; backward is the true inverse ego motion (static world)."""
    gt = rasterise_gt(inputs.frame_1, inputs.frame_2, inputs.spec)
    fw = np.where(gt.valid[None] > 0, gt.flow, gt.ego_flow)
    bw = ego_flow_cells(invert_se3(gt.T_2_from_1), inputs.spec)
    return torch.from_numpy(fw)[None].float(), torch.from_numpy(bw)[None].float()


FLOW_BASELINES = {
    "zero": zero_flow,
    "dis": dis_flow,
    "farneback": farneback_flow,
    "gt_flow": gt_flow,
}
