"""Loss settings: one frozen dataclass; the weights are the app's sliders.

Defaults follow the paper where it gives numbers: all three terms weighted 1 and the mask
regulariser added unweighted (Eq. 2 and Eqs. 5, 9, 11), UnFlow's occlusion thresholds and
pyramid weights. UnFlow itself weights its second-order smoothness 3.0; set
``w_spatial=3.0`` for that. See ``docs/losses.md`` for every decision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from flowcore.losses.occlusion import OCC_ALPHA1, OCC_ALPHA2

UNFLOW_PYRAMID_WEIGHTS = (12.7, 4.35, 3.9, 3.4, 1.1)  # finest first


@dataclass(frozen=True)
class LossConfig:
    """Weights and choices of the objective (paper Sec. III, V-A).

    Attributes:
        w_data, w_motion, w_spatial: weight of each term's robust part m * rho(|r|^2).
            Defaults 1, 0.003, 0.003, measured (docs/losses.md): rho is nearly L1, so the
            motion and spatial terms send a gradient of about 1 per cell for any residual,
            while the data term's, on sparse normalised height maps, is some 100x smaller
            per cell. At weights 1 : 1 : 1 neither free flow maps nor the network leave
            zero flow on one twin pair; at 0.03 free flow maps do and the network does not;
            at 0.003 the network learns the pair (EPE 7.0 -> 1.1 cells in 250 steps).
        w_mask_reg: weight of the mask regulariser eps(m) of every term, applied on top of
            that term's weight (total = sum_T w_T (robust_T + w_mask_reg eps_T)), so a term
            with w_T = 0 vanishes with its regulariser.
        pyramid_weights: per level, finest first (UnFlow's); levels beyond them weigh 0.
        data_layer_weights: per input layer, the weight of its squared residual in the data
            term (layer order of flowcore.grid.LAYER_NAMES: count, min_height, max_height,
            mean_intensity, shadow_height). Default: heights only. Measured on twin pairs
            (docs/losses.md): count and intensity carry the lidar's ground rings and the
            shadow layer its radial ray heights, patterns that move WITH the sensor, so
            with them in the data term zero flow scores better than the true flow; the
            height layers alone put the minimum at the true flow. The network still sees
            all layers as input.
        occ_alpha1, occ_alpha2: forward-backward thresholds (cells^2 for alpha2).
        use_occlusion: mask the data term with the forward-backward occlusion mask m_data.
            The mask is hard (no gradient), so a cell that the flows make inconsistent
            leaves the data term for free in the gradient; measured on one twin pair, a
            randomly initialised network escapes into "everything occluded" long before
            it finds the flow (docs/losses.md), so the default is off; switch it on to
            finetune a network that already predicts the flow.
        border: where a flow target leaves the grid. "empty" (default): the target reads
            an empty cell (zero padding, the prior of a top-view map beyond its extent)
            and the cell stays in the data term; a flow cannot escape its cost by leaving
            the grid. "mask": the target is not visible (m_data = 0) and pays eps(0);
            measured, that penalty (about 1 per cell) outweighs the data gain of the true
            ego flow on a 128-cell grid, so the loss then prefers zero flow.
        use_motion: motion term and motion-derived spatial mask. False gives Table I's
            "no motion/spatial consistency": UnFlow's plain unmasked second-order
            smoothness weighted by w_spatial (ids 1 and 2).
        use_spatial: the spatial (smoothness) term at all.
        residual_unit: unit of r_motion in m_motion and in the motion term.
        fit_weights: initial weights of the rigid fit: "occupancy" or "occupancy_x_mdata".
        fit_reweight_iters: refits weighted by the previous fit's m_motion.
        stop_gradient_through_fit: fit a detached flow (R, t are constants of the step).
        grad_through_motion_mask: let gradients flow through m_motion = 1 - tanh(|r|^2)
            in the motion term (then eps(m_motion) acts, as the paper intends it);
            False uses m_motion as a constant weight.
    """

    w_data: float = 1.0
    w_motion: float = 0.003
    w_spatial: float = 0.003
    w_mask_reg: float = 1.0
    pyramid_weights: tuple[float, ...] = UNFLOW_PYRAMID_WEIGHTS
    data_layer_weights: tuple[float, ...] = (0.0, 1.0, 1.0, 0.0, 0.0)
    occ_alpha1: float = OCC_ALPHA1
    occ_alpha2: float = OCC_ALPHA2
    use_occlusion: bool = False
    border: Literal["empty", "mask"] = "empty"
    use_motion: bool = True
    use_spatial: bool = True
    residual_unit: Literal["cells", "metres"] = "cells"
    fit_weights: Literal["occupancy", "occupancy_x_mdata"] = "occupancy_x_mdata"
    fit_reweight_iters: int = 2
    stop_gradient_through_fit: bool = True
    grad_through_motion_mask: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "pyramid_weights", tuple(float(x) for x in self.pyramid_weights))
        object.__setattr__(
            self, "data_layer_weights", tuple(float(x) for x in self.data_layer_weights)
        )
        if not self.data_layer_weights or any(
            not math.isfinite(x) or x < 0 for x in self.data_layer_weights
        ):
            raise ValueError(
                f"LossConfig.data_layer_weights must be non-empty, finite, >= 0: {self.data_layer_weights}"
            )
        for name in ("w_data", "w_motion", "w_spatial", "w_mask_reg", "occ_alpha1", "occ_alpha2"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or v < 0
            ):
                raise ValueError(f"LossConfig.{name} must be a finite number >= 0, got {v!r}")
        if not self.pyramid_weights or any(
            not math.isfinite(x) or x < 0 for x in self.pyramid_weights
        ):
            raise ValueError(
                f"LossConfig.pyramid_weights must be non-empty, finite, >= 0: {self.pyramid_weights}"
            )
        if self.border not in ("empty", "mask"):
            raise ValueError(f"LossConfig.border must be 'empty' or 'mask', got {self.border!r}")
        for name in (
            "use_occlusion",
            "use_motion",
            "use_spatial",
            "stop_gradient_through_fit",
            "grad_through_motion_mask",
        ):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"LossConfig.{name} must be a bool, got {getattr(self, name)!r}")
        if self.residual_unit not in ("cells", "metres"):
            raise ValueError(
                f"LossConfig.residual_unit must be 'cells' or 'metres', got {self.residual_unit!r}"
            )
        if self.fit_weights not in ("occupancy", "occupancy_x_mdata"):
            raise ValueError(
                f"LossConfig.fit_weights must be 'occupancy' or 'occupancy_x_mdata', got {self.fit_weights!r}"
            )
        if (
            isinstance(self.fit_reweight_iters, bool)
            or not isinstance(self.fit_reweight_iters, int)
            or self.fit_reweight_iters < 0
        ):
            raise ValueError(
                f"LossConfig.fit_reweight_iters must be an int >= 0, got {self.fit_reweight_iters!r}"
            )

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> LossConfig:
        """Strict: unknown keys raise ValueError; missing keys take the defaults."""
        from flowcore.config_io import from_dict

        return from_dict(cls, data, where="LossConfig")

    def to_dict(self) -> dict[str, Any]:
        """Plain builtins (tuples as lists), for YAML and JSON."""
        from flowcore.config_io import to_dict

        return to_dict(self)
