"""The camera frontend: FlowNetC on RGB images and UnFlow's losses over its flow pyramid.

Network: the grid's FlowNetC (:func:`flowcore.model.build_model`) with ``in_channels=3``
(:func:`build_camera_frontend`); its flows are in pixels of the input image, finest
first, as for grid maps.

Objective (paper Sec. III-IV: "optical flow network trained with UnFlow's losses"), per
pyramid level and direction, conventions of :mod:`flowcore.losses.objective`:

- data: the census term (:mod:`flowcore.camera.census`) at full resolution on the
  bilinearly up-sampled flow, m_data rho(d_H^2) + eps(m_data), averaged over the pixels
  whose census window fits the image;
- occlusion: m_data = UnFlow's forward-backward mask (:func:`occlusion_mask`, alpha1 0.01,
  alpha2 0.5 px^2 at full resolution) times the border mask (UnFlow also masks flows that
  leave the image), hard (no gradient), on by default as in UnFlow-CSS on KITTI
  (``use_occlusion``). A masked pixel pays the constant eps(0) ~ 1 but sends no gradient,
  so (as docs/losses.md measured for grid maps) an untrained network can drift into
  "occluded"; the paper starts its frontend from UnFlow's pretrained weights (Sec. IV-B).
  With ``use_occlusion=False`` m_data = 1 everywhere and a flow that leaves the image
  reads the zero padding (it cannot escape its cost);
- forward-backward: UnFlow's consistency term rho(|f_fw + f_bw(x + f_fw)|^2) on the
  visible pixels (weight 0.2, UnFlow's KITTI value);
- smoothness: UnFlow's second-order term at the level's own resolution on the flow in
  that level's pixels (:func:`flowcore.losses.terms.spatial_term` with an all-ones mask,
  weight 3.0, UnFlow's KITTI value), over the pixels whose 3x3 stencil fits;
- motion (optional, the paper's Sec. IV term): with ``motion`` given (F of each direction
  and the learned motion masks, e.g. from :class:`flowcore.camera.backend.MotionBackend`),
  :func:`flowcore.camera.motion.motion_consistency_term` at full resolution, regulariser
  rho((m_ref - m)^2) towards the reference mask when given.

Levels are weighted with UnFlow's pyramid weights (finest first) and the directions
summed: total = sum_T w_T (T + w_mask_reg reg_T).

Resolution of the coarse levels (``coarse_at_level_resolution``): by default every level's
census and forward-backward terms run at full resolution on its up-sampled flow. With the
option, levels after the finest run as UnFlow's implementation runs all of them: on the
images area-down-sampled to the level's own size, on the flow in that level's pixels, with
the occlusion thresholds unchanged (in that level's pixels). The finest level stays at
full resolution; the motion term stays at full resolution on every level (F is in
full-resolution pixels). Measured on a (4, 3, 128, 256) batch, one core: 3.3 s -> 1.2 s a
training step; the option exists for CPU training (``flowcore.camera.train``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from flowcore.camera.census import CENSUS_RADIUS, census_interior, census_term
from flowcore.camera.motion import motion_consistency_term
from flowcore.losses.config import UNFLOW_PYRAMID_WEIGHTS
from flowcore.losses.objective import upsample_flow
from flowcore.losses.occlusion import OCC_ALPHA1, OCC_ALPHA2, occlusion_mask
from flowcore.losses.robust import rho
from flowcore.losses.terms import interior_mask, masked_mean, spatial_term
from flowcore.losses.warp import backward_warp, border_mask
from flowcore.model import FlowNetC, ModelConfig, build_model

TERMS = ("census", "fb", "smooth", "motion")


def build_camera_frontend(config: ModelConfig | None = None, **options) -> FlowNetC:
    """FlowNetC for RGB pairs: ``config`` (default ``ModelConfig(in_channels=3)``) must have
    3 input channels; ``options`` go to :func:`flowcore.model.build_model`."""
    config = config or ModelConfig(in_channels=3)
    if config.in_channels != 3:
        raise ValueError(
            f"a camera frontend takes RGB: in_channels must be 3, got {config.in_channels}"
        )
    return build_model(config, **options)


def image_to_tensor(image: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 RGB -> (1, 3, H, W) float32 in [0, 1] (the losses' input)."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3), got {img.shape}")
    return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).float()[None] / 255.0


@dataclass(frozen=True)
class CameraLossConfig:
    """Weights and choices of the frontend objective (module docstring).

    Attributes:
        w_census, w_fb, w_smooth, w_motion: term weights (UnFlow KITTI: 1, 0.2, 3.0; the
            motion term is the paper's, 0 by default: it needs a motion).
        w_mask_reg: weight of the mask regularisers on top of their term's weight.
        pyramid_weights: per level, finest first (UnFlow's); later levels weigh 0.
        census_radius: 3 = 7 x 7 (UnFlow).
        use_occlusion: mask the census and fb terms with the forward-backward mask.
        occ_alpha1, occ_alpha2: its thresholds (alpha2 in px^2 at full resolution).
        coarse_at_level_resolution: levels after the finest at their own resolution
            (module docstring).
    """

    w_census: float = 1.0
    w_fb: float = 0.2
    w_smooth: float = 3.0
    w_motion: float = 0.0
    w_mask_reg: float = 1.0
    pyramid_weights: tuple[float, ...] = UNFLOW_PYRAMID_WEIGHTS
    census_radius: int = CENSUS_RADIUS
    use_occlusion: bool = True
    occ_alpha1: float = OCC_ALPHA1
    occ_alpha2: float = OCC_ALPHA2
    coarse_at_level_resolution: bool = False

    def __post_init__(self) -> None:
        for name in ("w_census", "w_fb", "w_smooth", "w_motion", "w_mask_reg"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.pyramid_weights or any(not w >= 0 for w in self.pyramid_weights):
            raise ValueError(f"pyramid_weights must be >= 0, got {self.pyramid_weights}")
        if self.census_radius < 1 or self.census_radius > 16:
            raise ValueError(f"census_radius must be in 1 ... 16, got {self.census_radius}")


@dataclass(frozen=True)
class CameraMotionInputs:
    """The backend's motion for the motion term: F_fw (B, 3, 3) of frame 1 -> 2, F_bw of
    2 -> 1 (:func:`flowcore.camera.motion.backward_fundamental`), the learned masks
    m_fw, m_bw (B, 1, H, W) and optional reference masks ref_fw, ref_bw."""

    F_fw: torch.Tensor
    F_bw: torch.Tensor
    m_fw: torch.Tensor
    m_bw: torch.Tensor
    ref_fw: torch.Tensor | None = None
    ref_bw: torch.Tensor | None = None


@dataclass(frozen=True)
class CameraLossResult:
    """Attributes:
    total: scalar with gradient.
    terms: detached scalars: for T in census, fb, smooth, motion: ``T`` (pyramid-weighted,
        fw + bw, before w_T), ``T_fw``, ``T_bw``, ``T_weighted``; ``mask_reg_data``
        (eps(m_data), a constant of the step: the mask is hard), ``mask_reg_motion``,
        ``mask_reg_weighted``. ``total`` = sum of the ``*_weighted``.
    masks: (B, 1, H, W) finest level's ``occlusion_fw/bw`` (m_data) and ``border_fw/bw``.
    flow_fw, flow_bw: (B, 2, H, W) finest flows up-sampled to the image (detached).
    """

    total: torch.Tensor
    terms: dict[str, torch.Tensor]
    masks: dict[str, torch.Tensor]
    flow_fw: torch.Tensor
    flow_bw: torch.Tensor


def _direction(img_a, img_b, flow_ab, full_ab, full_ba, config, motion):
    """Per-direction values (before level weights) and the maps of one level."""
    H, W = img_a.shape[-2:]
    h, w = flow_ab.shape[-2:]
    v: dict[str, torch.Tensor] = {}
    border = border_mask(full_ab)
    if config.use_occlusion:
        m_data = occlusion_mask(
            full_ab, full_ba, alpha1=config.occ_alpha1, alpha2=config.occ_alpha2
        )
        m_data = m_data * border
    else:
        m_data = torch.ones_like(border)
    inside = census_interior(H, W, radius=config.census_radius, like=img_a)
    robust, reg = census_term(img_a, img_b, full_ab, m_data, radius=config.census_radius)
    v["census"], v["mask_reg_data"] = masked_mean(robust, inside), masked_mean(reg, inside)
    fb = (full_ab + backward_warp(full_ba, full_ab)).square().sum(1, keepdim=True)
    v["fb"] = masked_mean(m_data * rho(fb), border)
    stride = flow_ab.new_tensor([W / w, H / h]).view(1, 2, 1, 1)
    flow_level = flow_ab / stride
    valid = interior_mask(h, w, like=flow_level)
    robust, _ = spatial_term(flow_level, torch.ones_like(flow_level[:, :1]))
    v["smooth"] = masked_mean(robust, valid)
    if motion is not None:
        F, m, ref = motion
        robust, reg = motion_consistency_term(full_ab, F, m, ref)
        v["motion"], v["mask_reg_motion"] = robust.mean(), reg.mean()
    else:
        v["motion"] = v["mask_reg_motion"] = flow_ab.new_zeros(())
    return v, {"occlusion": m_data, "border": border}


def _level_directions(image_1, image_2, fw, bw, config):
    """Both directions of a coarse level at its own resolution (module docstring)."""
    H, W = image_1.shape[-2:]
    h, w = fw.shape[-2:]
    img_1 = torch.nn.functional.interpolate(image_1, size=(h, w), mode="area")
    img_2 = torch.nn.functional.interpolate(image_2, size=(h, w), mode="area")
    stride = fw.new_tensor([W / w, H / h]).view(1, 2, 1, 1)
    fw_px, bw_px = fw / stride, bw / stride
    d_fw = _direction(img_1, img_2, fw_px, fw_px, bw_px, config, None)
    d_bw = _direction(img_2, img_1, bw_px, bw_px, fw_px, config, None)
    return d_fw, d_bw


def _check(img1, img2, flows_fw, flows_bw) -> None:
    if img1.ndim != 4 or img1.shape != img2.shape or img1.shape[1] != 3:
        raise ValueError(
            f"images must both be (B, 3, H, W); got {tuple(img1.shape)} and {tuple(img2.shape)}"
        )
    if not flows_fw or len(flows_fw) != len(flows_bw):
        raise ValueError(
            f"need equally many fw and bw levels (>= 1): {len(flows_fw)}, {len(flows_bw)}"
        )
    b, _, H, W = img1.shape
    for i, (fw, bw) in enumerate(zip(flows_fw, flows_bw, strict=True)):
        if (
            fw.ndim != 4
            or fw.shape[:2] != (b, 2)
            or fw.shape != bw.shape
            or fw.shape[-2] > H
            or fw.shape[-1] > W
        ):
            raise ValueError(
                f"level {i}: flows must be (B, 2, h, w) with B={b}, h <= {H}, w <= {W}; "
                f"got {tuple(fw.shape)} and {tuple(bw.shape)}"
            )


def camera_frontend_loss(
    image_1: torch.Tensor,
    image_2: torch.Tensor,
    flows_fw: list[torch.Tensor],
    flows_bw: list[torch.Tensor],
    config: CameraLossConfig = CameraLossConfig(),
    *,
    motion: CameraMotionInputs | None = None,
) -> CameraLossResult:
    """UnFlow's objective (plus the paper's optional motion term) over a flow pyramid.

    Args:
        image_1, image_2: (B, 3, H, W) RGB in [0, 1] (:func:`image_to_tensor`).
        flows_fw: levels FINEST FIRST, each (B, 2, h, w) f_{2<-1} in pixels of the image
            (FlowNetC's output); flows_bw: the same for f_{1<-2}.
        config: weights (:class:`CameraLossConfig`).
        motion: the backend's motion for the motion term (module docstring), or None.

    Returns:
        :class:`CameraLossResult`.
    """
    _check(image_1, image_2, flows_fw, flows_bw)
    size = tuple(image_1.shape[-2:])
    keys = (*TERMS, "mask_reg_data", "mask_reg_motion")
    sums = {f"{k}_{d}": image_1.new_zeros(()) for k in keys for d in ("fw", "bw")}
    finest = None
    for level, (fw, bw) in enumerate(zip(flows_fw, flows_bw, strict=True)):
        weight = config.pyramid_weights[level] if level < len(config.pyramid_weights) else 0.0
        if weight == 0.0 and level > 0:
            continue
        fw_full, bw_full = upsample_flow(fw, size), upsample_flow(bw, size)
        m_fw = m_bw = None
        if motion is not None:
            m_fw = (motion.F_fw, motion.m_fw, motion.ref_fw)
            m_bw = (motion.F_bw, motion.m_bw, motion.ref_bw)
        if level > 0 and config.coarse_at_level_resolution:
            d_fw, d_bw = _level_directions(image_1, image_2, fw, bw, config)
            if motion is not None:
                for d, full, m in ((d_fw, fw_full, m_fw), (d_bw, bw_full, m_bw)):
                    robust, reg = motion_consistency_term(full, *m)
                    d[0]["motion"], d[0]["mask_reg_motion"] = robust.mean(), reg.mean()
        else:
            d_fw = _direction(image_1, image_2, fw, fw_full, bw_full, config, m_fw)
            d_bw = _direction(image_2, image_1, bw, bw_full, fw_full, config, m_bw)
        for tag, (vals, _) in (("fw", d_fw), ("bw", d_bw)):
            for k, val in vals.items():
                sums[f"{k}_{tag}"] = sums[f"{k}_{tag}"] + weight * val
        if level == 0:
            finest = (d_fw[1], d_bw[1], fw_full, bw_full)
    assert finest is not None
    weights = {
        "census": config.w_census,
        "fb": config.w_fb,
        "smooth": config.w_smooth,
        "motion": config.w_motion if motion is not None else 0.0,
    }
    regs = {"census": "mask_reg_data", "motion": "mask_reg_motion"}
    total = image_1.new_zeros(())
    terms: dict[str, torch.Tensor] = {}
    reg_weighted = image_1.new_zeros(())
    for k in TERMS:
        both = sums[f"{k}_fw"] + sums[f"{k}_bw"]
        terms[k], terms[f"{k}_fw"], terms[f"{k}_bw"] = both, sums[f"{k}_fw"], sums[f"{k}_bw"]
        terms[f"{k}_weighted"] = weights[k] * both
        total = total + weights[k] * both
        if k in regs:
            reg = sums[f"{regs[k]}_fw"] + sums[f"{regs[k]}_bw"]
            terms[regs[k]] = reg
            reg_weighted = reg_weighted + weights[k] * config.w_mask_reg * reg
    total = total + reg_weighted
    terms["mask_reg_weighted"] = reg_weighted
    masks = {}
    for name in ("occlusion", "border"):
        masks[f"{name}_fw"], masks[f"{name}_bw"] = finest[0][name], finest[1][name]
    return CameraLossResult(
        total=total,
        terms={k: v.detach() for k, v in terms.items()},
        masks=masks,
        flow_fw=finest[2].detach(),
        flow_bw=finest[3].detach(),
    )


@torch.no_grad()
def analyse_camera_pair(
    image_1, image_2, flow_fw, flow_bw, config: CameraLossConfig = CameraLossConfig()
):
    """:func:`camera_frontend_loss` of one full-resolution flow pair (weight 1, no gradient)
    for flows from no pyramid (ground truth, DIS)."""
    return camera_frontend_loss(
        image_1, image_2, [flow_fw], [flow_bw], replace(config, pyramid_weights=(1.0,))
    )
