"""Forward-backward occlusion mask m_data (UnFlow, Meister et al. 2018, Sec. 3.2).

A cell of frame 1 counts as occluded where its forward flow and the backward flow found at
its target do not cancel:

    |f_fw + f_bw(x1 + f_fw)|^2 > alpha1 (|f_fw|^2 + |f_bw(x1 + f_fw)|^2) + alpha2

UnFlow's alpha1 = 0.01, alpha2 = 0.5 are in pixels; here they are in cells of the input
grid (the paper's Sec. III-A takes m_data "as proposed by Meister et al.").
"""

from __future__ import annotations

import torch

from flowcore.losses.warp import backward_warp

OCC_ALPHA1 = 0.01
OCC_ALPHA2 = 0.5


def occlusion_mask(
    flow_2_from_1: torch.Tensor,
    flow_1_from_2: torch.Tensor,
    *,
    alpha1: float = OCC_ALPHA1,
    alpha2: float = OCC_ALPHA2,
) -> torch.Tensor:
    """m_data for frame-1 cells: 1 = visible (consistent), 0 = occluded.

    A hard threshold, as in UnFlow, so it carries no gradient; the mask regulariser
    eps(m_data) is then a constant of the flow (a diagnostic: the share of occluded cells).
    Targets outside the grid read a zero backward flow and are usually flagged occluded;
    the border mask removes them from the loss anyway.

    Args:
        flow_2_from_1: (B, 2, H, W) forward flow in cells, sampled at frame-1 cells.
        flow_1_from_2: (B, 2, H, W) backward flow in cells, sampled at frame-2 cells.
        alpha1: relative tolerance (UnFlow 0.01).
        alpha2: absolute tolerance in cells^2 (UnFlow 0.5).

    Returns:
        (B, 1, H, W) float in {0, 1}.
    """
    if (
        flow_2_from_1.shape != flow_1_from_2.shape
        or flow_2_from_1.ndim != 4
        or flow_2_from_1.shape[1] != 2
    ):
        raise ValueError(
            f"flows must both be (B, 2, H, W); got {tuple(flow_2_from_1.shape)} and {tuple(flow_1_from_2.shape)}"
        )
    fw = flow_2_from_1.detach()
    bw_warped = backward_warp(flow_1_from_2.detach(), fw)
    diff_sq = (fw + bw_warped).square().sum(1, keepdim=True)
    mag_sq = fw.square().sum(1, keepdim=True) + bw_warped.square().sum(1, keepdim=True)
    occluded = diff_sq > alpha1 * mag_sq + alpha2
    return (~occluded).to(flow_2_from_1.dtype)
