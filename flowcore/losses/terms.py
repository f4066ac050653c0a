"""Per-cell loss terms of the paper's Sec. III, as pure functions.

Each term returns two per-cell maps, the robust part m * rho(|r|^2) and the mask
regulariser eps(m); :mod:`flowcore.losses.objective` averages them over the valid cells
and weights them. Flows are in cells, channel 0 along columns, 1 along rows.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from flowcore.losses.robust import eps, rho
from flowcore.losses.warp import backward_warp

# UnFlow's second-order stencils [1, -2, 1]: horizontal, vertical and both diagonals.
_SECOND_ORDER = torch.tensor(
    [
        [[0.0, 0.0, 0.0], [1.0, -2.0, 1.0], [0.0, 0.0, 0.0]],
        [[0.0, 1.0, 0.0], [0.0, -2.0, 0.0], [0.0, 1.0, 0.0]],
        [[1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 1.0]],
        [[0.0, 0.0, 1.0], [0.0, -2.0, 0.0], [1.0, 0.0, 0.0]],
    ]
)


def data_term(
    image_1: torch.Tensor,
    image_2: torch.Tensor,
    flow_2_from_1: torch.Tensor,
    m_data: torch.Tensor,
    *,
    layer_weights: tuple[float, ...] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_data = m_data rho(|p1(x1) - p2(x1 + f)|^2) + eps(m_data) (paper Eqs. 4-5).

    The squared norm runs over the C layers, each squared residual scaled by
    ``layer_weights[c]`` (all 1 when None; see ``LossConfig.data_layer_weights`` for why
    the defaults leave out the sensor-centred layers).

    Args:
        image_1, image_2: (B, C, H, W).
        flow_2_from_1: (B, 2, H, W) in cells.
        m_data: (B, 1, H, W) occlusion mask, 1 = visible.

    Returns:
        robust (B, 1, H, W) and regulariser (B, 1, H, W) per cell.
    """
    if image_1.shape != image_2.shape:
        raise ValueError(
            f"image_1 {tuple(image_1.shape)} and image_2 {tuple(image_2.shape)} differ"
        )
    r2 = (image_1 - backward_warp(image_2, flow_2_from_1)).square()
    if layer_weights is not None:
        if len(layer_weights) != r2.shape[1]:
            raise ValueError(f"{len(layer_weights)} layer weights for {r2.shape[1]} layers")
        r2 = r2 * torch.tensor(layer_weights, dtype=r2.dtype, device=r2.device).view(1, -1, 1, 1)
    return m_data * rho(r2.sum(1, keepdim=True)), eps(m_data)


def motion_term(
    r_motion: torch.Tensor, m_motion: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_motion = m_motion rho(|r_motion|^2) + eps(m_motion) (paper Eq. 9).

    Args:
        r_motion: (B, 2, h, w) motion residual f_motion - f_hat.
        m_motion: (B, 1, h, w) motion mask, 1 = static.

    Returns:
        robust (B, 1, h, w) and regulariser (B, 1, h, w) per cell.
    """
    return m_motion * rho(r_motion.square().sum(1, keepdim=True)), eps(m_motion)


def second_order_residual(flow: torch.Tensor) -> torch.Tensor:
    """r_spatial: second-order differences of each flow channel (paper Eq. 10, UnFlow).

    Args:
        flow: (B, 2, h, w).

    Returns:
        (B, 8, h, w): for channel k and stencil j (horizontal, vertical, diagonal,
        anti-diagonal) index 4 k + j; zero on the one-cell frame where a stencil does not
        fit (exclude it with :func:`interior_mask`).
    """
    if flow.ndim != 4 or flow.shape[1] != 2:
        raise ValueError(f"flow must be (B, 2, h, w), got {tuple(flow.shape)}")
    k = _SECOND_ORDER.to(device=flow.device, dtype=flow.dtype).unsqueeze(1)  # (4, 1, 3, 3)
    k = k.repeat(2, 1, 1, 1)  # (8, 1, 3, 3), grouped per channel
    if min(flow.shape[-2:]) < 3:
        return flow.new_zeros(flow.shape[0], 8, *flow.shape[-2:])
    out = F.conv2d(flow, k, groups=2)
    return F.pad(out, (1, 1, 1, 1))


def interior_mask(h: int, w: int, *, like: torch.Tensor) -> torch.Tensor:
    """(1, 1, h, w) mask of the cells whose 3x3 stencil lies inside the grid."""
    m = like.new_zeros(1, 1, h, w)
    if h >= 3 and w >= 3:
        m[..., 1:-1, 1:-1] = 1.0
    return m


def spatial_term(flow: torch.Tensor, m_spatial: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """L_spatial = m_spatial rho(|r_spatial|^2) + eps(m_spatial) (paper Eq. 11).

    Following the paper, one rho per cell of the squared norm over all 8 second-order
    differences (UnFlow instead sums a Charbonnier per stencil and channel).

    Args:
        flow: (B, 2, h, w).
        m_spatial: (B, 1, h, w) spatial mask (ones for UnFlow's plain smoothness).

    Returns:
        robust (B, 1, h, w) and regulariser (B, 1, h, w) per cell.
    """
    r = second_order_residual(flow)
    return m_spatial * rho(r.square().sum(1, keepdim=True)), eps(m_spatial)


def masked_mean(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean of x (B, 1, h, w) over the cells where valid (broadcastable) is 1; 0 when none.

    Normalisation: per-cell losses are averaged over all valid cells of the batch, so terms
    of pyramid levels of different size are comparable per cell.
    """
    valid = valid.expand_as(x)
    return (x * valid).sum() / valid.sum().clamp_min(1.0)
