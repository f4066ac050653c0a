"""Gaussian blur of every grid layer (paper Section V-A, "Preprocessing").

Lidar grids are sparse: warped reflections of one frame rarely land on reflections of the
other, so the data loss has vanishing gradients early on. Blurring every layer with a sigma
that shrinks during training widens the basin of attraction.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def gaussian_kernel_1d(sigma_cells: float, *, dtype=torch.float32, device=None) -> torch.Tensor:
    """Normalised 1D Gaussian (2r+1,) with r = ceil(3 sigma)."""
    radius = max(1, int(math.ceil(3.0 * sigma_cells)))
    x = torch.arange(-radius, radius + 1, dtype=dtype, device=device)
    k = torch.exp(-0.5 * (x / sigma_cells) ** 2)
    return k / k.sum()


def blur_layers(grid: torch.Tensor, sigma_cells: float) -> torch.Tensor:
    """Separable Gaussian blur of each channel of (B, C, H, W); sigma <= 0 returns the input.

    Zero padding: outside the grid there are no reflections, which is what the layers say.
    """
    if grid.ndim != 4:
        raise ValueError(f"expected (B,C,H,W), got {tuple(grid.shape)}")
    if sigma_cells <= 0:
        return grid
    c = grid.shape[1]
    k = gaussian_kernel_1d(sigma_cells, dtype=grid.dtype, device=grid.device)
    r = (k.numel() - 1) // 2
    kx = k.view(1, 1, 1, -1).expand(c, 1, 1, -1)
    ky = k.view(1, 1, -1, 1).expand(c, 1, -1, 1)
    out = F.conv2d(F.pad(grid, (r, r, 0, 0)), kx, groups=c)
    return F.conv2d(F.pad(out, (0, 0, r, r)), ky, groups=c)
