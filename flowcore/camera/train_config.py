"""Configuration of camera training (``flowviz train`` on a YAML with ``modality: camera``).

The paper trains its camera networks in three stages (Sec. IV-B): "the frontend network is
trained first with its own losses, then the backend with the frontend fixed, then both",
the frontend starting from UnFlow's pretrained weights. Those weights cannot be had
offline, and a FlowNetC trained from scratch with UnFlow's census loss did not move off
zero flow in 300 steps on this CPU (docs/camera_pipeline.md, "Training"), so a stage 0
stands in for the pretraining: the frontend regresses OpenCV DIS's forward-backward
consistent flow of the same pairs (label-free proxy targets, as in Zhu et al.'s "guided
optical flow learning", 2017). :class:`CameraScheduleConfig` gives each stage its step
count; they run in the order of :data:`STAGES`. Loaded
strictly like :mod:`flowcore.train.config` (unknown keys are errors naming the key).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flowcore.camera.backend import BackendConfig
from flowcore.camera.frontend import CameraLossConfig
from flowcore.config_io import check_int, check_number, dump_yaml, from_dict, load_yaml, to_dict
from flowcore.model.config import ModelConfig
from flowcore.train.config import (
    LR_RANGE,
    MAX_BATCH,
    MAX_SEED,
    RunConfig,
    check_id_list,
    check_seq_ids,
)

MODALITY = "camera"
STAGES = ("proxy", "frontend", "backend", "joint")


def _camera_model() -> ModelConfig:
    # +-8 conv3 cells at stride 2 = +-64 px at 1/8 resolution: the twin's flows at image
    # scale 0.5 are under 42 px at the 99th percentile (docs/camera_pipeline.md).
    # corr_normalise: cosine correlation (flowcore.model.config.ModelConfig)
    return ModelConfig(
        in_channels=3, width_mult=0.5, reduced_field=True, max_displacement=8, corr_normalise=True
    )


@dataclass(frozen=True)
class CameraDataConfig:
    """Training pairs (frame i, i+1) of twin sequences' ``image_2`` at ``camera_scale``,
    a random window ``crop_hw`` = (rows, cols) px of both images per sample."""

    twin_sequences: tuple[str, ...] = ("00", "01", "02", "03", "04", "05", "06", "07")
    frames_per_sequence: int = 100
    seed: int = 0
    camera_scale: float = 0.5
    crop_hw: tuple[int, int] = (128, 256)

    def __post_init__(self) -> None:
        check_id_list("data.twin_sequences", self.twin_sequences)
        object.__setattr__(self, "twin_sequences", tuple(self.twin_sequences))
        if not self.twin_sequences:
            raise ValueError("data.twin_sequences must name at least one sequence")
        if (
            isinstance(self.frames_per_sequence, bool)
            or not isinstance(self.frames_per_sequence, int)
            or self.frames_per_sequence < 2
        ):
            raise ValueError(
                f"data.frames_per_sequence must be an int >= 2, got {self.frames_per_sequence!r}"
            )
        check_int("data.seed", self.seed, lo=0, hi=MAX_SEED)
        check_number("data.camera_scale", self.camera_scale, lo=0.0, hi=1.0, lo_open=True)
        if len(self.crop_hw) != 2:
            raise ValueError(f"data.crop_hw must be two sizes >= 32 px, got {self.crop_hw!r}")
        for i, v in enumerate(self.crop_hw):
            check_int(f"data.crop_hw[{i}]", v, lo=32, hi=4096)


@dataclass(frozen=True)
class CameraScheduleConfig:
    """Steps per stage (module docstring), Adam's learning rates per stage, batch size."""

    batch_size: int = 4
    proxy_steps: int = 0
    frontend_steps: int = 2000
    backend_steps: int = 400
    joint_steps: int = 200
    lr_proxy: float = 1e-3
    lr_frontend: float = 3e-4
    lr_backend: float = 1e-4
    lr_joint: float = 5e-5  # the frontend's rate in stage 3 (the backend keeps lr_backend)
    betas: tuple[float, float] = (0.9, 0.999)
    grad_clip_norm: float = 10.0

    def __post_init__(self) -> None:
        for name in ("proxy_steps", "frontend_steps", "backend_steps", "joint_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"schedule.{name} must be an int >= 0, got {v!r}")
        if self.total_steps < 1:
            raise ValueError("the schedule has no steps: every stage has 0")
        check_int("schedule.batch_size", self.batch_size, lo=1, hi=MAX_BATCH)
        for name in ("lr_proxy", "lr_frontend", "lr_backend", "lr_joint"):
            check_number(f"schedule.{name}", getattr(self, name), lo=LR_RANGE[0], hi=LR_RANGE[1])
        check_number("schedule.grad_clip_norm", self.grad_clip_norm, lo=0.0, lo_open=True)
        betas = tuple(self.betas)
        if len(betas) != 2:
            raise ValueError(f"schedule.betas: must be two numbers, got {self.betas!r}")
        for i, b in enumerate(betas):
            check_number(f"schedule.betas[{i}]", b, lo=0.0, hi=1.0, hi_open=True)
        object.__setattr__(self, "betas", betas)

    @property
    def stage_steps(self) -> tuple[int, ...]:
        """Steps of each of :data:`STAGES`."""
        return (self.proxy_steps, self.frontend_steps, self.backend_steps, self.joint_steps)

    @property
    def total_steps(self) -> int:
        return sum(self.stage_steps)

    def stage_at(self, step: int) -> str:
        """The stage of 0-based step ``step`` (module docstring); steps past the schedule
        (``--steps`` beyond it) are ``joint``."""
        end = 0
        for name, n in zip(STAGES, self.stage_steps, strict=True):
            end += n
            if step < end:
                return name
        return "joint"


@dataclass(frozen=True)
class CameraTrainConfig:
    """Everything a camera training run needs; written to ``RUN_DIR/config.yaml``.

    ``loss`` is the frontend objective of stages 1 and 3 (its ``w_motion`` is used in stage
    3 only); stage 2 minimises the motion-consistency term plus ``loss.w_mask_reg`` times
    the reference-mask regulariser.
    """

    modality: str = MODALITY
    name: str = "camera"
    model: ModelConfig = field(default_factory=_camera_model)
    backend: BackendConfig = field(default_factory=lambda: BackendConfig(width=16))
    loss: CameraLossConfig = field(
        default_factory=lambda: CameraLossConfig(
            use_occlusion=False, coarse_at_level_resolution=True, w_motion=1.0
        )
    )
    data: CameraDataConfig = field(default_factory=CameraDataConfig)
    schedule: CameraScheduleConfig = field(default_factory=CameraScheduleConfig)
    run: RunConfig = field(default_factory=lambda: RunConfig(checkpoint_every=25))

    def __post_init__(self) -> None:
        if self.modality != MODALITY:
            raise ValueError(f"modality must be {MODALITY!r}, got {self.modality!r}")
        if self.model.in_channels != 3:
            raise ValueError(f"model.in_channels must be 3 (RGB), got {self.model.in_channels}")


def is_camera_config(data: dict[str, Any]) -> bool:
    """Whether a loaded YAML mapping is a camera training config (``modality: camera``)."""
    return isinstance(data, dict) and data.get("modality") == MODALITY


def load_camera_train_config(path: str | Path) -> CameraTrainConfig:
    """Read a camera YAML config strictly (unknown keys anywhere are errors naming the key)."""
    from flowcore.errors import DataFormatError
    from flowcore.model.memory import check_training_memory

    data = load_yaml(path)
    try:
        config = from_dict(CameraTrainConfig, data)
        check_seq_ids("data.twin_sequences", config.data.twin_sequences, twin=True)
        cells = max(config.data.crop_hw)
        check_training_memory(config.model, batch=config.schedule.batch_size, cells=cells)
    except (TypeError, ValueError) as exc:
        raise DataFormatError(path, str(exc)) from None
    return config


def save_camera_train_config(config: CameraTrainConfig, path: str | Path) -> None:
    dump_yaml(to_dict(config), path)
