"""Motion residual, motion mask and spatial mask (paper Sec. III-B, III-C and V-A).

Decision (unit of the residual, PAPER.md open choice): r_motion is measured in CELLS by
default. m_motion = 1 - tanh(|r|^2) halves at |r| ~ 0.74 of its unit; in cells (0.15 m)
that is 0.11 m per frame (~1.1 m/s at 10 Hz), so pedestrians and slow cars already count as
moving while sub-cell estimation noise keeps the static world near 1 (|r| = 0.25 cell ->
0.94). In metres it would halve only at 0.74 m per frame (~27 km/h relative speed), and
most of KITTI's traffic would count as static. Cells also put r_motion in the unit of the
data and spatial residuals. "metres" stays available as a setting.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F

from flowcore.grid.spec import GridSpec, flow_cells_to_metres

ResidualUnit = Literal["cells", "metres"]

# Sobel along columns (x) and rows (y). The largest response of a mask with values in
# [0, 1] is 4 (a full step across the stencil: 1 + 2 + 1), hence the normalisation below.
_SOBEL_X = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]])
_SOBEL_MAX = 4.0


def motion_residual(
    motion_flow: torch.Tensor, flow: torch.Tensor, *, spec: GridSpec, unit: ResidualUnit = "cells"
) -> torch.Tensor:
    """r_motion = f_motion - f_hat (paper Eq. 8) in ``unit``.

    Args:
        motion_flow: (B, 2, h, w) rigid motion flow in cells.
        flow: (B, 2, h, w) estimated flow in cells.
        spec: the grid (for the cell size when ``unit == "metres"``).

    Returns:
        (B, 2, h, w): in cells (d_col, d_row), or in metres (dx, dy).
    """
    if motion_flow.shape != flow.shape:
        raise ValueError(
            f"motion_flow {tuple(motion_flow.shape)} and flow {tuple(flow.shape)} differ"
        )
    r = motion_flow - flow
    if unit == "cells":
        return r
    if unit == "metres":
        return flow_cells_to_metres(r, spec.cell_m)
    raise ValueError(f"unit must be 'cells' or 'metres', got {unit!r}")


def motion_mask(r_motion_sq: torch.Tensor) -> torch.Tensor:
    """m_motion = 1 - tanh(|r_motion|^2) (paper Sec. V-A, "Mask Estimation").

    Evaluated as 2 sigmoid(-2 u), the same function, which unlike 1 - tanh(u) does not
    round to exactly 0 in float32 once u > ~9; the reweighted rigid fit relies on the
    relative size of these small values.

    Args:
        r_motion_sq: (B, 1, h, w) squared residual norm (any shape works), >= 0.

    Returns:
        Same shape, in (0, 1]: 1 = static, 0 = moving.
    """
    return 2.0 * torch.sigmoid(-2.0 * r_motion_sq)


def spatial_mask(m_motion: torch.Tensor) -> torch.Tensor:
    """m_spatial from the normalised Sobel derivatives of m_motion (paper Sec. V-A).

    Decision (normalisation): each Sobel response is divided by 4, its largest possible
    value for a mask in [0, 1], and

        m_spatial = 1 - clamp(sqrt(gx^2 + gy^2), 0, 1)

    so a sharp static/moving boundary gives 0 on the cells straddling it (flow may jump
    there), a uniform mask gives 1, and a soft mask edge something between. Borders are
    replicate-padded so the grid's edge is no motion edge.

    Args:
        m_motion: (B, 1, h, w) motion mask in [0, 1].

    Returns:
        (B, 1, h, w) in [0, 1]: 1 = smooth flow expected, low at motion-mask edges.
    """
    if m_motion.ndim != 4 or m_motion.shape[1] != 1:
        raise ValueError(f"m_motion must be (B, 1, h, w), got {tuple(m_motion.shape)}")
    kx = _SOBEL_X.to(device=m_motion.device, dtype=m_motion.dtype) / _SOBEL_MAX
    kernels = torch.stack([kx, kx.T]).unsqueeze(1)  # (2, 1, 3, 3): along columns, along rows
    padded = F.pad(m_motion, (1, 1, 1, 1), mode="replicate")
    g = F.conv2d(padded, kernels)
    # clamp_min keeps sqrt's gradient finite on flat regions (where g = 0).
    mag = g.square().sum(1, keepdim=True).clamp_min(torch.finfo(g.dtype).tiny).sqrt()
    return 1.0 - mag.clamp(0.0, 1.0)
