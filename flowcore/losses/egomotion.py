"""The ego-motion estimate used by the motion term: a reweighted rigid fit of the flow.

Decisions (PAPER.md open choices), exposed in :class:`~flowcore.losses.config.LossConfig`:

- Weights. The fit starts from the caller's weights (occupancy, optionally times m_data:
  only cells with reflections carry a flow the data term constrains, and occluded cells
  carry none). It is then refitted ``reweight_iters`` times with those weights multiplied
  by m_motion of the previous fit ("m_motion of the previous iteration", taken within one
  call so the losses stay pure functions): moving objects get m_motion ~ 0 and stop
  biasing the ego motion. A refit whose weights are all zero keeps the previous estimate.
- Gradients. With ``stop_gradient=True`` (the default) the fit sees a detached flow: the
  motion term then pulls every cell towards the consensus motion of the static world,
  a pseudo-label, instead of also dragging the consensus towards outliers, and no
  gradient passes the atan2 of near-degenerate fits. With False, gradients flow through
  the closed form into the flow (never into the weights, which are selections).
"""

from __future__ import annotations

import torch

from flowcore.grid.spec import GridSpec
from flowcore.losses.masks import ResidualUnit, motion_mask, motion_residual
from flowcore.losses.rigid import _fit_rigid_from_flow, motion_flow_cells


def estimate_motion(
    flow_2_from_1: torch.Tensor,
    weights: torch.Tensor,
    spec: GridSpec,
    *,
    reweight_iters: int = 2,
    residual_unit: ResidualUnit = "cells",
    stop_gradient: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Rigid (R, t) of T_2_from_1 from the flow, robust to moving objects.

    Args:
        flow_2_from_1: (B, 2, h, w) flow in cells of the full grid.
        weights: (B, 1, h, w) initial fit weights (>= 0).
        spec: the grid geometry.
        reweight_iters: refits weighted by the previous fit's m_motion (0 = plain fit).
        residual_unit: unit of r_motion inside m_motion.
        stop_gradient: fit a detached flow.

    Returns:
        R (B, 2, 2), t (B, 2) in metres; identity where the weights are all zero.
    """
    if reweight_iters < 0:
        raise ValueError(f"reweight_iters must be >= 0, got {reweight_iters}")
    flow = flow_2_from_1.detach() if stop_gradient else flow_2_from_1
    weights = weights.detach()
    h, w = flow.shape[-2:]
    R, t, _, _ = _fit_rigid_from_flow(flow, weights, spec)
    for _ in range(reweight_iters):
        with torch.no_grad():
            f_motion = motion_flow_cells(R.detach(), t.detach(), spec, h, w)
            r = motion_residual(f_motion, flow.detach(), spec=spec, unit=residual_unit)
            m = motion_mask(r.square().sum(1, keepdim=True))
        R_new, t_new, has, _ = _fit_rigid_from_flow(flow, weights * m, spec)
        R = torch.where(has[:, None, None], R_new, R)
        t = torch.where(has[:, None], t_new, t)
    return R, t
