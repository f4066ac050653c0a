"""What makes the extraction adapt to the flow it is given (issue 20, docs/extract.md).

- **Thresholds from the flow's own residual spread.** The inlier threshold of every level
  is ``k`` robust standard deviations of level 0's residual vectors (the ego fit's
  R x1 + t - (x1 + f(x1)) over all weighted cells): sigma = 1.4826 * MAD, the median
  absolute deviation from the median, pooled over both components. The static world is
  most of the cells, so the movers (and the flow's gross errors) barely move the median:
  the MAD tolerates up to half the cells being outliers. For an isotropic Gaussian
  residual of scale sigma a norm above k sigma has probability exp(-k^2 / 2) (1.1 % at
  k = 3). The threshold is clipped to [floor, ceil]: the floor is the ground-truth flow's
  own fixed threshold (its residual spread is ~0, and blends of two motions need some
  room, flowcore.extract.config), the ceiling keeps a near-garbage flow from swallowing
  the movers into the static world.
- **Confidence weights**: :func:`consistency_weights`, UnFlow's forward-backward
  consistency (flowcore.losses.occlusion, the mask the network's own loss uses) turned
  into a soft weight: an inconsistent cell still belongs to a level, it only counts
  less in the fits.
- **Spatial coherence**: :func:`coherent_mask`, a level k >= 1 keeps the connected parts
  (after closing gaps of ``merge_gap``) that hold at least ``min_cells`` of its cells, and
  fills the holes of those parts with candidate cells that no earlier level took.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import ndimage

from flowcore.losses.occlusion import occlusion_mask

MAD_TO_SIGMA = 1.4826  # 1 / Phi^-1(3/4): the MAD of a Gaussian is 0.6745 sigma
_EIGHT = np.ones((3, 3), bool)


def robust_sigma(residual: np.ndarray) -> float:
    """sigma = 1.4826 * MAD of the (N, D) residual vectors (or (N,) signed residuals),
    pooled over the D components after removing each component's median. 0.0 for no
    residual."""
    e = np.asarray(residual, dtype=np.float64)
    if e.size == 0:
        return 0.0
    if e.ndim == 1:
        e = e[:, None]
    dev = np.abs(e - np.median(e, axis=0))
    return float(MAD_TO_SIGMA * np.median(dev))


def adaptive_threshold(sigma: float, *, k: float, floor: float, ceil: float) -> float:
    """k * sigma clipped to [floor, ceil] (module docstring)."""
    if not floor > 0 or ceil < floor:
        raise ValueError(f"need 0 < floor <= ceil, got {floor}, {ceil}")
    return float(np.clip(k * sigma, floor, ceil))


def consistency_weights(
    flow_fw: np.ndarray, flow_bw: np.ndarray, *, floor: float = 0.1
) -> np.ndarray:
    """(H, W) float32 in [floor, 1]: 1 where the forward flow (2, H, W) and the backward
    flow (2, H, W) agree (UnFlow's test, :func:`flowcore.losses.occlusion.occlusion_mask`),
    ``floor`` where they do not (module docstring)."""
    if not 0 < floor <= 1:
        raise ValueError(f"floor must be in (0, 1], got {floor}")
    fw = torch.from_numpy(np.ascontiguousarray(flow_fw, dtype=np.float32))[None]
    bw = torch.from_numpy(np.ascontiguousarray(flow_bw, dtype=np.float32))[None]
    m = occlusion_mask(fw, bw)[0, 0].numpy()
    return (floor + (1.0 - floor) * m).astype(np.float32)


def coherent_mask(
    mask: np.ndarray, candidates: np.ndarray, *, min_cells: int, merge_gap: int
) -> np.ndarray:
    """(H, W) bool: the parts of ``mask`` (connected after closing gaps of ``merge_gap``)
    with >= ``min_cells`` cells, their holes filled with ``candidates`` cells."""
    radius = (merge_gap + 1) // 2
    grown = ndimage.binary_dilation(mask, _EIGHT, iterations=radius) if radius else mask
    labels, n = ndimage.label(grown, structure=_EIGHT)
    if n == 0:
        return mask.copy()
    sizes = np.bincount(labels[mask], minlength=n + 1)
    keep_lab = np.flatnonzero(sizes >= min_cells)
    keep_lab = keep_lab[keep_lab > 0]
    kept = np.isin(labels, keep_lab)
    filled = ndimage.binary_fill_holes(
        ndimage.binary_closing(kept & mask, _EIGHT, iterations=max(radius, 1))
    )
    return (kept & mask) | (filled & candidates)
