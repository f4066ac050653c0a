"""The camera's motion-consistency term and the motion-mask regulariser (paper Sec. III-B, IV).

For a motion (R, t) with fundamental matrix F (:mod:`flowcore.camera.geometry`):

    f_motion(x1) = P_{F x1}(x1 + f_hat(x1)) - x1      (the flow the motion allows nearest f_hat)
    r_motion     = f_motion - f_hat                  (|r_motion| = epipolar error, pixels)
    L_motion     = m_motion rho(|r_motion|^2) + eps_ref(m_motion)

Mask regulariser (decision; the paper: "by punishing the difference of this reference
mask to the inlier probabilities, zero weight will be avoided"): the paper's mask
regulariser eps(m) = rho((1 - m)^2) (Sec. III-A) with the target 1 replaced by the
reference mask m_ref (:func:`flowcore.camera.fundamental.reference_mask`):

    eps_ref(m) = rho((m_ref - m)^2)

so eps_ref = eps where m_ref = 1 (Zhou et al.'s "inlier probability one"), and where the
8-point fit calls a pixel an outlier the learned mask may drop it without paying.
Gradients flow through the flow, F (hence the backend's motion parameters) and m_motion;
m_ref is a constant target.
"""

from __future__ import annotations

import torch

from flowcore.camera.geometry import epipolar_motion_flow
from flowcore.losses.robust import rho
from flowcore.losses.terms import masked_mean


def reference_regulariser(m_motion: torch.Tensor, m_ref: torch.Tensor) -> torch.Tensor:
    """eps_ref(m) = rho((m_ref - m)^2), elementwise (module docstring); m_ref detached."""
    return rho((m_ref.detach() - m_motion).square())


def backward_fundamental(F_fw: torch.Tensor) -> torch.Tensor:
    """F of the backward pair (frame 2 -> frame 1): F^T, (..., 3, 3)."""
    return F_fw.transpose(-1, -2)


def motion_consistency_term(
    flow: torch.Tensor,
    F: torch.Tensor,
    m_motion: torch.Tensor,
    m_ref: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel L_motion (module docstring).

    Args:
        flow: (B, 2, H, W) frontend flow f_hat in pixels.
        F: (3, 3) or (B, 3, 3) fundamental matrix of the motion.
        m_motion: (B, 1, H, W) learned motion mask (inlier probability), 1 = static.
        m_ref: (B, 1, H, W) reference mask; None = Zhou's target 1 (eps(m)).

    Returns:
        robust (B, 1, H, W) = m rho(|r_motion|^2) and regulariser (B, 1, H, W).
    """
    if m_motion.shape != (flow.shape[0], 1, *flow.shape[-2:]):
        raise ValueError(
            f"m_motion must be (B, 1, H, W) = {(flow.shape[0], 1, *flow.shape[-2:])}, "
            f"got {tuple(m_motion.shape)}"
        )
    r = epipolar_motion_flow(flow, F) - flow
    target = torch.ones_like(m_motion) if m_ref is None else m_ref
    return m_motion * rho(r.square().sum(1, keepdim=True)), reference_regulariser(m_motion, target)


def motion_consistency_loss(
    flow: torch.Tensor,
    F: torch.Tensor,
    m_motion: torch.Tensor,
    *,
    m_ref: torch.Tensor | None = None,
    valid: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Means of :func:`motion_consistency_term` over ``valid`` (B, 1, H, W) pixels (default
    all): (robust scalar, regulariser scalar), both with gradient."""
    robust, reg = motion_consistency_term(flow, F, m_motion, m_ref)
    if valid is None:
        return robust.mean(), reg.mean()
    return masked_mean(robust, valid), masked_mean(reg, valid)
