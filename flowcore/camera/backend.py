"""The backend: motion and motion mask from an image pair (paper Sec. IV). Pure PyTorch.

"To extract motion, a separate encoder is used and its output is fed into a
fully-connected layer, that performs regression on the five parameters roll, pitch and
yaw angle of the camera as well as pitch and yaw angle of the translation vector ... the
reference mask is stacked to the input of the encoder."

Input (decision where the paper is silent): image 1, image 2 (RGB in [0, 1], centred by
-0.5), the reference mask, and with ``use_flow_input`` (default) the frontend's flow
divided by ``flow_scale_px``: the motion is a property of the flow, and the paper adds
the backend "to the frontend network". Without it the encoder sees the images and the
mask only. For the recursive extraction the caller stacks 1 - m_ref instead (paper).

Layout (``width`` = c; LeakyReLU 0.1 after every conv, :class:`flowcore.model.flownetc.
ConvStack`): conv1 7/2 c, conv2 5/2 2c, conv3 3/2 4c, conv4 3/2 8c, conv5 3/2 8c, global
average pooling (so any image size works), fully connected 8c -> 5 (zero-initialised:
the untrained backend predicts "straight ahead, no rotation", :func:`motion_from_params`).
Motion-mask head: conv 3/1 on cat(conv2, conv4 up-sampled to conv2's size) -> 1 logit at
1/4 resolution, bilinearly up-sampled, sigmoid: the inlier probability m_motion in (0, 1)
(bias ``mask_bias_init`` = 2: m ~ 0.88 at the start, mostly static as a driving scene).

Regulariser of the mask towards the reference mask: rho((m_ref - m)^2)
(:func:`flowcore.camera.motion.reference_regulariser`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from flowcore.camera.geometry import fundamental_from_motion, motion_from_params
from flowcore.model.flownetc import ConvStack

Tensor = torch.Tensor


@dataclass(frozen=True)
class BackendConfig:
    """Attributes:
    width: channels of conv1 (the stack doubles to 8 width).
    use_flow_input: stack the frontend flow to the input (module docstring).
    flow_scale_px: the flow is divided by this before entering the encoder.
    leaky_slope: of every LeakyReLU (FlowNet, UnFlow: 0.1).
    mask_bias_init: initial logit of the motion mask.
    """

    width: int = 32
    use_flow_input: bool = True
    flow_scale_px: float = 20.0
    leaky_slope: float = 0.1
    mask_bias_init: float = 2.0

    def __post_init__(self) -> None:
        if isinstance(self.width, bool) or not isinstance(self.width, int) or self.width < 1:
            raise ValueError(f"width must be a positive int, got {self.width!r}")
        if self.width > 1024:
            raise ValueError(f"width must be <= 1024 (conv1 channels), got {self.width}")
        if not self.flow_scale_px > 0:
            raise ValueError(f"flow_scale_px must be > 0, got {self.flow_scale_px}")

    @property
    def in_channels(self) -> int:
        return 3 + 3 + 1 + (2 if self.use_flow_input else 0)


@dataclass(frozen=True)
class BackendOutput:
    """params (B, 5) rad [roll, pitch, yaw, t_pitch, t_yaw]; R (B, 3, 3), t_unit (B, 3) of
    T_cam_2_from_1; motion_mask (B, 1, H, W) in (0, 1), 1 = static; mask_logits the same
    before the sigmoid."""

    params: Tensor
    R: Tensor
    t_unit: Tensor
    motion_mask: Tensor
    mask_logits: Tensor

    def fundamental(self, K: Tensor) -> Tensor:
        """(B, 3, 3) F of the estimated motion for intrinsics K (3, 3) or (B, 3, 3)."""
        return fundamental_from_motion(K, self.R, self.t_unit)


class MotionBackend(nn.Module):
    """Encoder + fully connected motion regression + motion-mask head (module docstring)."""

    def __init__(self, config: BackendConfig = BackendConfig()):
        super().__init__()
        self.config = config
        c, s = config.width, config.leaky_slope
        layers = [
            ("conv1", c, 7, 2),
            ("conv2", 2 * c, 5, 2),
            ("conv3", 4 * c, 3, 2),
            ("conv4", 8 * c, 3, 2),
            ("conv5", 8 * c, 3, 2),
        ]
        self.encoder = ConvStack(config.in_channels, layers, slope=s)
        self.fc = nn.Linear(8 * c, 5)
        self.mask_head = nn.Sequential(
            nn.Conv2d(2 * c + 8 * c, 2 * c, 3, 1, 1),
            nn.LeakyReLU(s, inplace=True),
            nn.Conv2d(2 * c, 1, 3, 1, 1),
        )
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, a=s, nonlinearity="leaky_relu")
                nn.init.zeros_(m.bias)
        nn.init.zeros_(self.fc.weight)
        nn.init.zeros_(self.fc.bias)
        with torch.no_grad():
            self.mask_head[-1].weight.mul_(0.1)
            self.mask_head[-1].bias.fill_(config.mask_bias_init)

    def _inputs(self, image_1, image_2, ref_mask, flow) -> Tensor:
        b, _, h, w = image_1.shape
        if image_1.ndim != 4 or image_1.shape != image_2.shape or image_1.shape[1] != 3:
            raise ValueError(
                f"images must both be (B, 3, H, W); got {tuple(image_1.shape)}, {tuple(image_2.shape)}"
            )
        if tuple(ref_mask.shape) != (b, 1, h, w):
            raise ValueError(
                f"ref_mask must be (B, 1, H, W) = {(b, 1, h, w)}, got {tuple(ref_mask.shape)}"
            )
        parts = [image_1 - 0.5, image_2 - 0.5, ref_mask]
        if self.config.use_flow_input:
            if flow is None or tuple(flow.shape) != (b, 2, h, w):
                got = None if flow is None else tuple(flow.shape)
                raise ValueError(
                    f"use_flow_input: flow must be (B, 2, H, W) = {(b, 2, h, w)}, got {got}"
                )
            parts.append(flow / self.config.flow_scale_px)
        return torch.cat(parts, 1)

    def forward(
        self, image_1: Tensor, image_2: Tensor, ref_mask: Tensor, flow: Tensor | None = None
    ) -> BackendOutput:
        """image_1, image_2: (B, 3, H, W) RGB in [0, 1]; ref_mask: (B, 1, H, W) in [0, 1]
        (or its inverse for an object level); flow: (B, 2, H, W) px (with
        ``use_flow_input``) -> :class:`BackendOutput`."""
        x = self._inputs(image_1, image_2, ref_mask, flow)
        taps = self.encoder(x)
        params = self.fc(taps["conv5"].mean(dim=(2, 3)))
        R, t = motion_from_params(params)
        c2 = taps["conv2"]
        up = F.interpolate(taps["conv4"], size=c2.shape[-2:], mode="bilinear", align_corners=False)
        logits = self.mask_head(torch.cat([c2, up], 1))
        logits = F.interpolate(
            logits, size=image_1.shape[-2:], mode="bilinear", align_corners=False
        )
        return BackendOutput(params, R, t, torch.sigmoid(logits), logits)


def build_backend(config: BackendConfig = BackendConfig()) -> MotionBackend:
    """The backend for ``config`` (every hyperparameter is in :class:`BackendConfig`)."""
    return MotionBackend(config)
