"""Configuration of the flow network (FlowNetC, Dosovitskiy et al. 2015; paper Section V-B).

The two switches are the paper's Table I columns: ``reduced_field`` (R) drops conv6 and
conv6_1 so the decoder starts at conv5_1, and ``half_res`` (H) adds one up-convolution so
the finest flow is at 1/2 instead of 1/4 of the grid resolution.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ModelConfig:
    """Hyperparameters of :class:`flowcore.model.flownetc.FlowNetC`.

    in_channels: grid layers per frame (Section V: reflections, min/max height, intensity,
        shadow height -> 5).
    width_mult: factor on every convolution's channel count (FlowNet's 64 ... 1024); the 441
        correlation channels and the 2 flow channels are not convolution widths and stay.
    reduced_field: (R) drop conv6/conv6_1, halving the theoretical receptive field of the
        deepest feature (383 -> 191 cells); the paper sizes it to cover ~135 cells, the KITTI
        maxima of 2.5 m and 5 deg between frames at 0.15 m cells.
    half_res: (H) one more up-convolution: finest flow at 1/2 resolution instead of 1/4.
    max_displacement, corr_stride: correlation search radius and step on conv3 features, in
        conv3 cells (FlowNetC: 20 and 2 -> 21 x 21 = 441 channels).
    leaky_slope: negative slope of every LeakyReLU (FlowNet, UnFlow: 0.1).
    corr_normalise: (not FlowNetC's) correlate unit-length features, so that each
        correlation channel is the cosine similarity in [-1, 1] whatever the features'
        magnitude. The camera frontend uses it: with FlowNetC's mean of raw products its
        conv3 features shrank 5x and the correlation 50x in 1000 steps on RGB, and the
        flow stayed at zero (docs/camera_pipeline.md, "Training").
    """

    in_channels: int = 5
    width_mult: float = 1.0
    reduced_field: bool = False
    half_res: bool = False
    max_displacement: int = 20
    corr_stride: int = 2
    leaky_slope: float = 0.1
    corr_normalise: bool = False

    def __post_init__(self) -> None:
        for name in ("reduced_field", "half_res", "corr_normalise"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ModelConfig.{name} must be a bool, got {getattr(self, name)!r}")
        for name in ("in_channels", "max_displacement", "corr_stride"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"ModelConfig.{name} must be an int, got {v!r}")
        for name in ("width_mult", "leaky_slope"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"ModelConfig.{name} must be a finite number, got {v!r}")
        if not isinstance(self.in_channels, int) or self.in_channels < 1:
            raise ValueError(
                f"ModelConfig.in_channels must be a positive int, got {self.in_channels!r}"
            )
        if not self.width_mult > 0:
            raise ValueError(f"ModelConfig.width_mult must be > 0, got {self.width_mult!r}")
        if self.corr_stride < 1 or self.max_displacement < 0:
            raise ValueError(
                f"ModelConfig needs corr_stride >= 1 and max_displacement >= 0, got "
                f"{self.corr_stride} and {self.max_displacement}"
            )
        if self.max_displacement % self.corr_stride:
            # The correlation visits displacements -d, -d+s, ..., d; it must end on d exactly.
            raise ValueError(
                f"ModelConfig.max_displacement ({self.max_displacement}) must be a multiple of "
                f"corr_stride ({self.corr_stride})"
            )
        if not 0 <= self.leaky_slope < 1:
            raise ValueError(f"ModelConfig.leaky_slope must be in [0, 1), got {self.leaky_slope!r}")

    @property
    def corr_channels(self) -> int:
        """Correlation output channels: (2 d / s + 1)^2, 441 for FlowNetC."""
        return (2 * (self.max_displacement // self.corr_stride) + 1) ** 2

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> ModelConfig:
        """Build from a mapping (a YAML ``model:`` section); unknown keys raise ValueError."""
        data = dict(data or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown ModelConfig key(s) {unknown}; allowed: {sorted(names)}")
        return cls(**data)
