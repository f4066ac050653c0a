"""Backward warping of frame 2 onto frame 1 and the mask of flow that stays in the grid.

Cell-centre convention (:mod:`flowcore.conventions`): the centre of cell (row r, column c)
sits at continuous coordinate (c, r), so the grid spans [0, W-1] x [0, H-1] between its
outermost centres. ``grid_sample(..., align_corners=True)`` maps -1 and +1 to exactly those
outermost centres, which is why it is used here.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def _check_flow(flow: torch.Tensor, name: str) -> None:
    if flow.ndim != 4 or flow.shape[1] != 2:
        raise ValueError(f"{name} must be (B, 2, H, W), got {tuple(flow.shape)}")


def sample_positions(flow_2_from_1: torch.Tensor) -> torch.Tensor:
    """Where each frame-1 cell lands in frame 2: x1 + f, in continuous cell coordinates.

    Args:
        flow_2_from_1: (B, 2, H, W) in cells, channel 0 along columns, 1 along rows.

    Returns:
        (B, 2, H, W): channel 0 the column, channel 1 the row of x1 + f(x1).
    """
    _check_flow(flow_2_from_1, "flow_2_from_1")
    _, _, h, w = flow_2_from_1.shape
    dev, dt = flow_2_from_1.device, flow_2_from_1.dtype
    cols = torch.arange(w, device=dev, dtype=dt).view(1, 1, w).expand(1, h, w)
    rows = torch.arange(h, device=dev, dtype=dt).view(1, h, 1).expand(1, h, w)
    base = torch.cat([cols, rows], dim=0).unsqueeze(0)  # (1, 2, H, W)
    return base + flow_2_from_1


def backward_warp(image_2: torch.Tensor, flow_2_from_1: torch.Tensor) -> torch.Tensor:
    """Bilinearly sample frame 2 at x1 + f_{2<-1}(x1): the paper's p_2(x2_hat) (Sec. III-A).

    Samples outside the grid read zeros; exclude them with :func:`border_mask`.
    Differentiable in both the image and the flow.

    Args:
        image_2: (B, C, H, W) frame-2 values.
        flow_2_from_1: (B, 2, H, W) flow in cells sampled at frame-1 cells.

    Returns:
        (B, C, H, W) frame 2 warped into frame 1 (equal to image_1 where the flow is right).
    """
    _check_flow(flow_2_from_1, "flow_2_from_1")
    if (
        image_2.ndim != 4
        or image_2.shape[0] != flow_2_from_1.shape[0]
        or image_2.shape[-2:] != flow_2_from_1.shape[-2:]
    ):
        raise ValueError(
            f"image_2 must be (B, C, H, W) matching flow (B, 2, H, W); got {tuple(image_2.shape)} and {tuple(flow_2_from_1.shape)}"
        )
    _, _, h, w = image_2.shape
    pos = sample_positions(flow_2_from_1.to(image_2.dtype))
    # align_corners=True: normalised -1/+1 are the centres of the first/last cell. A
    # one-cell axis has no extent; any sample on it reads that cell's centre line.
    gx = 2.0 * pos[:, 0] / max(w - 1, 1) - 1.0
    gy = 2.0 * pos[:, 1] / max(h - 1, 1) - 1.0
    grid = torch.stack([gx, gy], dim=-1)  # (B, H, W, 2), x (columns) first as grid_sample wants
    return F.grid_sample(image_2, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def border_mask(flow_2_from_1: torch.Tensor) -> torch.Tensor:
    """1 where x1 + f lies within [0, W-1] x [0, H-1], the span of the cell centres.

    There bilinear sampling reads real cells only (no zero padding), so the data term is
    defined; this is the valid set I_1 of the paper's Eq. (3). A hard mask: no gradient.

    Args:
        flow_2_from_1: (B, 2, H, W) in cells.

    Returns:
        (B, 1, H, W) float in {0, 1}, same dtype and device as the flow.
    """
    pos = sample_positions(flow_2_from_1.detach())
    h, w = flow_2_from_1.shape[-2:]
    inside = (pos[:, 0] >= 0) & (pos[:, 0] <= w - 1) & (pos[:, 1] >= 0) & (pos[:, 1] <= h - 1)
    return inside.unsqueeze(1).to(flow_2_from_1.dtype)
