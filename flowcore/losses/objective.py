"""The full objective over a flow pyramid (paper Eqs. 2-3), and the same maps for one pair.

Per pyramid level and direction (forward 2<-1 on frame-1 cells, backward 1<-2 on frame-2
cells), with the level's flow (B, 2, h, w) in cells of the full grid:

- data and motion terms at full resolution on the bilinearly up-sampled flow (values need
  no rescaling), so every level is measured on the same grid maps and valid cells;
- the rigid fit on the level's own samples, weighted by the area average of the full
  resolution weights (the up-sampled flow has no more degrees of freedom, and the fit
  costs (h w) instead of (H W));
- the spatial term at the level's own resolution, on the flow in that level's cells (as
  UnFlow does): second differences of a bilinearly up-sampled flow vanish between the
  coarse samples and would not measure its smoothness. Its mask comes from m_motion
  evaluated at the same coarse samples with the same rigid fit.

Valid sets (paper Eq. 3): I = cells whose flow lands inside the grid (border mask), for the
spatial term further restricted to cells whose 3x3 stencil fits. Per-cell losses are
averaged over the valid cells of the batch; levels are summed with ``pyramid_weights``.

Gradients (decisions, see docs/losses.md): m_data and the border masks are hard (no
gradient); the rigid fit sees a detached flow unless ``stop_gradient_through_fit`` is
False; m_motion passes gradients in the motion term when ``grad_through_motion_mask``;
m_spatial is built from a detached m_motion (a gradient through it would reward making
motion-mask edges wherever the flow is rough), so eps(m_spatial), like eps(m_data), is a
diagnostic constant of the step.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F

from flowcore.grid.spec import GridSpec
from flowcore.losses.config import LossConfig
from flowcore.losses.egomotion import estimate_motion
from flowcore.losses.masks import motion_mask, motion_residual, spatial_mask
from flowcore.losses.occlusion import occlusion_mask
from flowcore.losses.rigid import motion_flow_cells
from flowcore.losses.terms import data_term, interior_mask, masked_mean, motion_term, spatial_term
from flowcore.losses.warp import border_mask

TERMS = ("data", "motion", "spatial")


@dataclass(frozen=True)
class LossResult:
    """Scalar loss, per-term scalars and the finest level's maps (all maps detached).

    Attributes:
        total: scalar with gradient, sum_T w_T (robust_T + w_mask_reg eps_T) over enabled T.
        terms: scalar tensors (detached). For T in data, motion, spatial: ``T`` (pyramid-
            weighted, forward + backward, before w_T), ``T_fw``, ``T_bw``, ``T_weighted``
            (what enters total; 0 for a disabled term). Mask regularisers:
            ``mask_reg_data``, ``mask_reg_motion``, ``mask_reg_spatial``, their sum
            ``mask_reg`` and ``mask_reg_weighted``. ``total`` = sum of the four
            ``*_weighted``. Disabled terms are still computed as diagnostics.
        masks: (B, 1, H, W) each: ``occlusion_fw/bw`` (m_data), ``motion_fw/bw``,
            ``spatial_fw/bw`` (computed at the level's resolution and bilinearly up-sampled;
            derived from m_motion even when use_motion is False, for display),
            ``border_fw/bw``.
        motion_flow_fw, motion_flow_bw: (B, 2, H, W) rigid motion flow in cells.
        flow_fw, flow_bw: (B, 2, H, W) the finest level's flow up-sampled to the grid.
        R_fw, t_fw: (B, 2, 2), (B, 2) metric estimate of T_2_from_1; R_bw, t_bw of T_1_from_2.
    """

    total: torch.Tensor
    terms: dict[str, torch.Tensor]
    masks: dict[str, torch.Tensor]
    motion_flow_fw: torch.Tensor
    motion_flow_bw: torch.Tensor
    flow_fw: torch.Tensor
    flow_bw: torch.Tensor
    R_fw: torch.Tensor
    t_fw: torch.Tensor
    R_bw: torch.Tensor
    t_bw: torch.Tensor


@dataclass(frozen=True)
class _Direction:
    """One direction at one level: six scalars and the maps of :class:`LossResult`."""

    values: dict[str, torch.Tensor]  # data, motion, spatial, mask_reg_{data,motion,spatial}
    maps: dict[str, torch.Tensor]


def upsample_flow(flow: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, 2, h, w) -> (B, 2, H, W) bilinear (align_corners=False); values already in cells."""
    if tuple(flow.shape[-2:]) == tuple(size):
        return flow
    return F.interpolate(flow, size=size, mode="bilinear", align_corners=False)


def _direction(
    image_a: torch.Tensor,
    image_b: torch.Tensor,
    flow_ab: torch.Tensor,
    flow_ab_full: torch.Tensor,
    flow_ba_full: torch.Tensor,
    occupancy_a: torch.Tensor,
    config: LossConfig,
    spec: GridSpec,
) -> _Direction:
    """Terms for flow a -> b (sampled at frame-a cells) at one level."""
    H, W = image_a.shape[-2:]
    h, w = flow_ab.shape[-2:]
    v: dict[str, torch.Tensor] = {}

    # Data consistency (Sec. III-A), averaged over ALL cells. Averaging over the
    # border-valid cells only would let the network shrink that set for free: measured,
    # a data-only run pushed every flow off the grid within 80 steps (loss 0).
    # With border "empty" a target outside the grid reads an empty cell (zero padding)
    # and stays in the term; with "mask" it is not visible. See LossConfig.border.
    border = border_mask(flow_ab_full)
    if config.use_occlusion:
        m_data = occlusion_mask(
            flow_ab_full, flow_ba_full, alpha1=config.occ_alpha1, alpha2=config.occ_alpha2
        )
    else:
        m_data = torch.ones_like(border)
    if config.border == "mask":
        m_data = m_data * border
    data_on = config.w_data > 0
    with contextlib.nullcontext() if data_on else torch.no_grad():
        robust, reg = data_term(
            image_a, image_b, flow_ab_full, m_data, layer_weights=config.data_layer_weights
        )
        v["data"], v["mask_reg_data"] = robust.mean(), reg.mean()

    # Motion consistency (Sec. III-B, V-A). Computed even when disabled: the maps and the
    # diagnostic value are shown by the app. The rigid fit runs on the level's own samples
    # (h x w degrees of freedom; the up-sampled flow adds none) with area-averaged weights.
    motion_on = config.use_motion and config.w_motion > 0
    fit_w = occupancy_a.to(flow_ab_full.dtype)
    if config.fit_weights == "occupancy_x_mdata":
        fit_w = fit_w * m_data
    if (h, w) != (H, W):
        fit_w = F.interpolate(fit_w, size=(h, w), mode="area")
    with contextlib.nullcontext() if motion_on else torch.no_grad():
        R, t = estimate_motion(
            flow_ab,
            fit_w,
            spec,
            reweight_iters=config.fit_reweight_iters,
            residual_unit=config.residual_unit,
            stop_gradient=config.stop_gradient_through_fit,
        )
        f_motion = motion_flow_cells(R, t, spec, H, W)
        r = motion_residual(f_motion, flow_ab_full, spec=spec, unit=config.residual_unit)
        r_sq = r.square().sum(1, keepdim=True)
        m_motion = motion_mask(r_sq if config.grad_through_motion_mask else r_sq.detach())
        robust, reg = motion_term(r, m_motion)
        v["motion"], v["mask_reg_motion"] = masked_mean(robust, border), masked_mean(reg, border)

    # Spatial consistency (Sec. III-C) at the level's resolution, flow in level cells.
    stride = flow_ab.new_tensor([W / w, H / h]).view(1, 2, 1, 1)
    flow_level = flow_ab / stride
    valid = border_mask(flow_level) * interior_mask(h, w, like=flow_level)
    with torch.no_grad():
        f_motion_level = motion_flow_cells(R.detach(), t.detach(), spec, h, w)
        r_level = motion_residual(
            f_motion_level, flow_ab.detach(), spec=spec, unit=config.residual_unit
        )
        m_spatial = spatial_mask(motion_mask(r_level.square().sum(1, keepdim=True)))
    spatial_on = config.use_spatial and config.w_spatial > 0
    with contextlib.nullcontext() if spatial_on else torch.no_grad():
        if config.use_motion:
            robust, reg = spatial_term(flow_level, m_spatial)
            v["mask_reg_spatial"] = masked_mean(reg, valid)
        else:
            # UnFlow's plain second-order smoothness: no mask, hence no mask regulariser.
            robust, _ = spatial_term(flow_level, torch.ones_like(m_spatial))
            v["mask_reg_spatial"] = flow_level.new_zeros(())
        v["spatial"] = masked_mean(robust, valid)

    maps = {
        "occlusion": m_data,
        "border": border,
        "motion": m_motion.detach(),
        "spatial": upsample_flow(m_spatial, (H, W)),
        "motion_flow": f_motion.detach(),
        "flow": flow_ab_full.detach(),
        "R": R.detach(),
        "t": t.detach(),
    }
    return _Direction(values=v, maps=maps)


def _check_inputs(grid_1, grid_2, flows_fw, flows_bw, occupancy_1, occupancy_2, spec) -> None:
    if grid_1.ndim != 4 or grid_1.shape != grid_2.shape:
        raise ValueError(
            f"grid_1 and grid_2 must be equal (B, C, H, W); got {tuple(grid_1.shape)}, {tuple(grid_2.shape)}"
        )
    b, _, H, W = grid_1.shape
    if (H, W) != spec.shape:
        raise ValueError(f"grids are {H} x {W} but the spec is {spec.shape[0]} x {spec.shape[1]}")
    for name, occ in (("occupancy_1", occupancy_1), ("occupancy_2", occupancy_2)):
        if tuple(occ.shape) != (b, 1, H, W):
            raise ValueError(
                f"{name} must be (B, 1, H, W) = {(b, 1, H, W)}, got {tuple(occ.shape)}"
            )
    if not flows_fw or len(flows_fw) != len(flows_bw):
        raise ValueError(
            f"need equally many forward and backward levels (>= 1); got {len(flows_fw)}, {len(flows_bw)}"
        )
    for i, (fw, bw) in enumerate(zip(flows_fw, flows_bw, strict=True)):
        if (
            fw.ndim != 4
            or fw.shape[:2] != (b, 2)
            or fw.shape != bw.shape
            or fw.shape[-2] > H
            or fw.shape[-1] > W
        ):
            raise ValueError(
                f"level {i}: flows must both be (B, 2, h, w) with B={b}, h <= {H}, w <= {W}; "
                f"got {tuple(fw.shape)} and {tuple(bw.shape)}"
            )


def compute_losses(
    grid_1: torch.Tensor,
    grid_2: torch.Tensor,
    flows_fw: list[torch.Tensor],
    flows_bw: list[torch.Tensor],
    *,
    occupancy_1: torch.Tensor,
    occupancy_2: torch.Tensor,
    config: LossConfig,
    spec: GridSpec,
) -> LossResult:
    """The paper's objective L (Eq. 3) over a flow pyramid, both directions.

    Args:
        grid_1, grid_2: (B, C, H, W) network inputs of frames 1 and 2, (H, W) = spec.shape.
        flows_fw: levels FINEST FIRST, each (B, 2, h, w) f_{2<-1} in cells of the full grid.
        flows_bw: the same for f_{1<-2}.
        occupancy_1, occupancy_2: (B, 1, H, W) 1 where a cell holds reflections.
        config: weights and choices.
        spec: the grid geometry.

    Returns:
        :class:`LossResult`; the maps are those of the finest level.
    """
    _check_inputs(grid_1, grid_2, flows_fw, flows_bw, occupancy_1, occupancy_2, spec)
    size = tuple(grid_1.shape[-2:])
    sums = {
        f"{k}_{d}": grid_1.new_zeros(())
        for k in (*TERMS, *(f"mask_reg_{t}" for t in TERMS))
        for d in ("fw", "bw")
    }
    finest: tuple[_Direction, _Direction] | None = None
    for level, (fw, bw) in enumerate(zip(flows_fw, flows_bw, strict=True)):
        weight = config.pyramid_weights[level] if level < len(config.pyramid_weights) else 0.0
        if weight == 0.0 and level > 0:
            continue  # contributes nothing; the finest level is kept for its maps
        fw_full, bw_full = upsample_flow(fw, size), upsample_flow(bw, size)
        d_fw = _direction(grid_1, grid_2, fw, fw_full, bw_full, occupancy_1, config, spec)
        d_bw = _direction(grid_2, grid_1, bw, bw_full, fw_full, occupancy_2, config, spec)
        for tag, d in (("fw", d_fw), ("bw", d_bw)):
            for k, val in d.values.items():
                sums[f"{k}_{tag}"] = sums[f"{k}_{tag}"] + weight * val
        if level == 0:
            finest = (d_fw, d_bw)
    assert finest is not None

    enabled = {
        "data": config.w_data,
        "motion": config.w_motion if config.use_motion else 0.0,
        "spatial": config.w_spatial if config.use_spatial else 0.0,
    }
    total = grid_1.new_zeros(())
    terms: dict[str, torch.Tensor] = {}
    mask_reg_weighted = grid_1.new_zeros(())
    for k in TERMS:
        both = sums[f"{k}_fw"] + sums[f"{k}_bw"]
        reg = sums[f"mask_reg_{k}_fw"] + sums[f"mask_reg_{k}_bw"]
        weighted = enabled[k] * both if enabled[k] > 0 else both.new_zeros(())
        reg_weighted = enabled[k] * config.w_mask_reg * reg if enabled[k] > 0 else reg.new_zeros(())
        total = total + weighted + reg_weighted
        mask_reg_weighted = mask_reg_weighted + reg_weighted
        terms[k], terms[f"{k}_fw"], terms[f"{k}_bw"] = both, sums[f"{k}_fw"], sums[f"{k}_bw"]
        terms[f"{k}_weighted"] = weighted
        terms[f"mask_reg_{k}"] = reg
    if not total.requires_grad and torch.is_grad_enabled() and flows_fw[0].requires_grad:
        # Every weight at 0 (e.g. all sliders down in a finetune job): keep total attached
        # to the flows so that backward() gives zero gradients instead of raising.
        total = total + 0.0 * flows_fw[0].sum()
    terms["mask_reg"] = sum(terms[f"mask_reg_{k}"] for k in TERMS)
    terms["mask_reg_weighted"] = mask_reg_weighted
    terms = {k: v.detach() for k, v in terms.items()}

    fw_maps, bw_maps = finest[0].maps, finest[1].maps
    masks = {}
    for name in ("occlusion", "motion", "spatial", "border"):
        masks[f"{name}_fw"], masks[f"{name}_bw"] = fw_maps[name], bw_maps[name]
    return LossResult(
        total=total,
        terms=terms,
        masks=masks,
        motion_flow_fw=fw_maps["motion_flow"],
        motion_flow_bw=bw_maps["motion_flow"],
        flow_fw=fw_maps["flow"],
        flow_bw=bw_maps["flow"],
        R_fw=fw_maps["R"],
        t_fw=fw_maps["t"],
        R_bw=bw_maps["R"],
        t_bw=bw_maps["t"],
    )


@torch.no_grad()
def analyse_pair(
    grid_1: torch.Tensor,
    grid_2: torch.Tensor,
    flow_fw_full: torch.Tensor,
    flow_bw_full: torch.Tensor,
    *,
    occupancy_1: torch.Tensor,
    occupancy_2: torch.Tensor,
    config: LossConfig,
    spec: GridSpec,
) -> LossResult:
    """Maps, rigid fits and per-term losses for one full-resolution flow pair, no gradient.

    For flows that come from no network pyramid (ground truth, a classical baseline, the
    network's up-sampled output). The single level has weight 1, so the terms are plain
    per-cell means (``compute_losses`` on the same input would scale them by
    ``pyramid_weights[0]``).

    Args:
        grid_1, grid_2: (B, C, H, W); flow_fw_full, flow_bw_full: (B, 2, H, W) in cells;
        occupancy_1, occupancy_2: (B, 1, H, W).
    """
    if tuple(flow_fw_full.shape[-2:]) != tuple(grid_1.shape[-2:]):
        raise ValueError(
            f"flows must be full resolution {tuple(grid_1.shape[-2:])}, got {tuple(flow_fw_full.shape)}"
        )
    return compute_losses(
        grid_1,
        grid_2,
        [flow_fw_full],
        [flow_bw_full],
        occupancy_1=occupancy_1,
        occupancy_2=occupancy_2,
        config=replace(config, pyramid_weights=(1.0,)),
        spec=spec,
    )


def reweight_losses(losses: dict[str, float], config: LossConfig) -> dict[str, float]:
    """``PairResult.losses`` (the terms of :func:`compute_losses` as floats, plus
    ``total``) re-weighted for ``config``'s weights, without recomputing anything.

    Only the weighted entries (``<term>_weighted``, ``mask_reg_weighted``, ``total``)
    depend on the weights ``w_*``; the unweighted terms and every map do not (the weights
    only switch gradients on and off), so a slider move costs this sum, not a pair. Raises
    KeyError when ``losses`` lacks a term.
    """
    enabled = {
        "data": config.w_data,
        "motion": config.w_motion if config.use_motion else 0.0,
        "spatial": config.w_spatial if config.use_spatial else 0.0,
    }
    out = dict(losses)
    total = mask_reg_weighted = 0.0
    for k in TERMS:
        w = enabled[k]
        weighted = w * losses[k] if w > 0 else 0.0
        reg_weighted = w * config.w_mask_reg * losses[f"mask_reg_{k}"] if w > 0 else 0.0
        out[f"{k}_weighted"] = weighted
        total += weighted + reg_weighted
        mask_reg_weighted += reg_weighted
    out["mask_reg_weighted"] = mask_reg_weighted
    out["total"] = total
    return out
