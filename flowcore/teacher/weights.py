"""Per-cell weights of the teacher term in training (issue 16): movers weighted up.

The teacher's label of a training window is the exact ego flow on static cells and one
rigid motion per moving cluster (:mod:`flowcore.teacher.flow`). Movers are 1-2 % of the
confident cells, so a confidence-weighted mean EPE is nearly all static cells, and the
students of docs/campaign.md learned the static world and lost the movers (box IoU).
:func:`mover_weighted_confidence` finds the movers in the label itself: the static part of a
window's label is one rigid motion, so a weighted least-squares rigid fit of the label
(:func:`flowcore.losses.rigid.fit_rigid_from_flow`) reproduces it, and cells whose label
departs from that fit by more than ``mover_cells`` are the movers. It reads no ground
truth: only the teacher's own label.
"""

from __future__ import annotations

import torch

from flowcore.grid.spec import GridSpec
from flowcore.losses.rigid import fit_rigid_from_flow, motion_flow_cells


def label_movers(
    target_cells: torch.Tensor,
    confidence: torch.Tensor,
    spec: GridSpec,
    *,
    mover_cells: float = 1.0,
) -> torch.Tensor:
    """(B, 1, H, W) bool: confident cells whose label is not the label's own rigid motion.

    Args:
        target_cells: (B, 2, H, W) the teacher's flow f_{2<-1} in cells of the window.
        confidence: (B, 1, H, W) in [0, 1] (0 = no label).
        spec: the window's geometry (H = W = spec.size).
        mover_cells: distance from the fitted rigid flow, in cells, above which a label moves.
    """
    with torch.no_grad():
        R, t = fit_rigid_from_flow(target_cells.float(), confidence.float(), spec)
        ego = motion_flow_cells(R, t, spec, *target_cells.shape[-2:])
        departure = (target_cells.float() - ego).norm(dim=1, keepdim=True)
        return (departure > mover_cells) & (confidence > 0)


def mover_weighted_confidence(
    target_cells: torch.Tensor,
    confidence: torch.Tensor,
    spec: GridSpec,
    *,
    mover_weight: float,
    mover_cells: float = 1.0,
) -> torch.Tensor:
    """(B, 1, H, W) the confidence with the label's movers (:func:`label_movers`) weighted
    ``mover_weight`` times (1: the confidence unchanged)."""
    if mover_weight == 1.0:
        return confidence
    movers = label_movers(target_cells, confidence, spec, mover_cells=mover_cells)
    return confidence * torch.where(movers, mover_weight, 1.0).to(confidence.dtype)
