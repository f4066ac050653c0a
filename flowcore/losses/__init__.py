"""Losses, masks and the rigid fit of the method (paper Sec. III and V-A); see docs/losses.md.

Pure torch functions that follow the device of their inputs. Flow is (B, 2, H, W) in cells
(channel 0 along columns, 1 along rows); masks are 1 = valid / static / visible.
"""

from flowcore.losses.config import UNFLOW_PYRAMID_WEIGHTS, LossConfig
from flowcore.losses.egomotion import estimate_motion
from flowcore.losses.masks import motion_mask, motion_residual, spatial_mask
from flowcore.losses.objective import (
    LossResult,
    analyse_pair,
    compute_losses,
    reweight_losses,
    upsample_flow,
)
from flowcore.losses.occlusion import occlusion_mask
from flowcore.losses.rigid import (
    centres_xy,
    fit_rigid_2d,
    fit_rigid_2d_numpy,
    fit_rigid_from_flow,
    motion_flow_cells,
    rigid_to_matrix,
)
from flowcore.losses.robust import eps, rho
from flowcore.losses.terms import (
    data_term,
    interior_mask,
    masked_mean,
    motion_term,
    second_order_residual,
    spatial_term,
)
from flowcore.losses.warp import backward_warp, border_mask, sample_positions

__all__ = [
    "UNFLOW_PYRAMID_WEIGHTS",
    "LossConfig",
    "LossResult",
    "reweight_losses",
    "analyse_pair",
    "backward_warp",
    "border_mask",
    "centres_xy",
    "compute_losses",
    "data_term",
    "eps",
    "estimate_motion",
    "fit_rigid_2d",
    "fit_rigid_2d_numpy",
    "fit_rigid_from_flow",
    "interior_mask",
    "masked_mean",
    "motion_flow_cells",
    "motion_mask",
    "motion_residual",
    "motion_term",
    "occlusion_mask",
    "rho",
    "rigid_to_matrix",
    "sample_positions",
    "second_order_residual",
    "spatial_mask",
    "spatial_term",
    "upsample_flow",
]
