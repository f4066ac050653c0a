"""Request and response bodies of the REST API (DESIGN.md "REST contract").

Request models forbid unknown fields and non-finite numbers, so a malformed body is a 422
with the offending field named, never a 500. Response floats go through :func:`finite` so
that a NaN loss becomes ``null`` instead of invalid JSON.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, create_model

from app.jobs import MAX_FINETUNE_STEPS
from app.state import LOSS_WEIGHT_FIELDS, MAX_FPS, MIN_FPS


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


def finite(x) -> float | None:
    """A JSON-safe float: None for NaN/inf/None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def finite_dict(d: dict) -> dict[str, float | None]:
    return {str(k): finite(v) for k, v in d.items()}


def matrix(T: np.ndarray) -> list[list[float | None]]:
    return [[finite(v) for v in row] for row in np.asarray(T, dtype=np.float64)]


# -- health, sequences, current -------------------------------------------------------------
class CacheOut(BaseModel):
    entries: int
    bytes: int
    max_entries: int
    max_bytes: int
    hits: int
    misses: int
    evictions: int


class ModelOut(BaseModel):
    version: int
    checkpoint_path: str | None
    untrained: bool
    note: str | None
    finetuned: bool
    parameters: int


class HealthOut(BaseModel):
    status: Literal["ok"]
    version: str
    viewer_port: int | None
    model: ModelOut
    cache: CacheOut


class SequenceSummary(BaseModel):
    seq: str
    source: str
    frames: int | None = Field(description="number of frames; null until the sequence is opened")
    current: bool


class SequenceDetail(BaseModel):
    seq: str
    source: str
    frames: int
    first_pair_frame: int = Field(
        description="frame i's result is the pair (i-1, i); frame 0 has none"
    )
    views: list[str]
    legends: list[str]


class CurrentOut(BaseModel):
    seq: str
    frame: int
    playing: bool
    fps: float
    version: int
    frames: int


class CurrentUpdate(Strict):
    seq: str | None = Field(default=None, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    frame: int | None = Field(default=None, ge=0, le=10_000_000)
    playing: bool | None = None
    fps: FiniteFloat | None = Field(default=None, ge=MIN_FPS, le=MAX_FPS)
    step: int | None = Field(
        default=None, ge=-1000, le=1000, description="move by this many frames"
    )


# -- frame results ----------------------------------------------------------------------------
class TransformOut(BaseModel):
    T_2_from_1: list[list[float | None]] = Field(description="4x4 fitted rigid motion, metres")
    yaw_deg: float | None
    translation_m: list[float | None]


class ResultOut(BaseModel):
    seq: str
    frame: int
    pair: tuple[int, int]
    transform: TransformOut
    reference_T_2_from_1: list[list[float | None]] | None
    losses: dict[str, float | None]
    metrics: dict[str, float | None]
    timings_ms: dict[str, float | None]
    views: list[str]
    model_version: int


class BoxOut(BaseModel):
    centre_lidar: list[float | None]
    size_lwh: list[float | None]
    yaw_rad: float | None
    track_id: int
    cls: str


class BoxesOut(BaseModel):
    seq: str
    frame: int
    last: list[BoxOut] = Field(description="frame i-1's labels, in frame i-1's lidar frame (blue)")
    current: list[BoxOut] = Field(description="frame i's labels, in frame i's lidar frame (red)")
    propagated: list[BoxOut] = Field(
        description="frame i-1's boxes moved by the flow, in frame i's lidar frame (green)"
    )


class TrackOut(BaseModel):
    frames: list[int]
    positions: list[list[float | None]] = Field(
        description="x, y, z in frame 0's lidar frame, metres"
    )
    yaw_rad: list[float | None]


class TrajectoryOut(BaseModel):
    seq: str
    frames: int
    frame: Literal["lidar_0"]
    estimated: TrackOut
    reference: TrackOut | None
    reference_note: str | None
    computed_now: int
    complete: bool


# -- loss weights, finetune, model ------------------------------------------------------------
LossWeightsUpdate = create_model(
    "LossWeightsUpdate",
    __config__=ConfigDict(extra="forbid"),
    **{
        name: (FiniteFloat | None, Field(default=None, ge=0.0, le=1000.0))
        for name in LOSS_WEIGHT_FIELDS
    },
)
LossWeightsOut = create_model(
    "LossWeightsOut", **{name: (float, ...) for name in LOSS_WEIGHT_FIELDS}
)


class FinetuneSettingsBody(Strict):
    steps: int | None = Field(default=None, ge=1, le=MAX_FINETUNE_STEPS)
    lr: FiniteFloat | None = Field(default=None, gt=0.0, le=1e-2)
    sigma_cells: FiniteFloat | None = Field(default=None, ge=0.0, le=8.0)


class FinetuneSettingsOut(BaseModel):
    steps: int
    lr: float
    sigma_cells: float


class FinetuneRequest(FinetuneSettingsBody):
    seq: str | None = Field(default=None, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    frame: int | None = Field(default=None, ge=0, le=10_000_000)


class JobOut(BaseModel):
    id: str
    state: Literal["queued", "running", "done", "failed", "discarded"]
    seq: str
    frame: int
    steps: int
    lr: float
    sigma_cells: float
    progress: float
    steps_done: int
    terms_before: dict[str, float | None] | None
    terms_after: dict[str, float | None] | None
    curve: list[dict[str, float | None]]
    rolled_back: bool
    reason: str | None
    error: str | None
    model_version_before: int | None
    model_version_after: int | None


class SaveRequest(Strict):
    path: str = Field(min_length=1, max_length=4096, description="a new .pt file; never overwrites")


class SaveOut(BaseModel):
    path: str
    model_version: int


class ExtractRequest(Strict):
    seq: str | None = Field(default=None, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    frame: int = Field(ge=0, le=10_000_000)
    modality: Literal["grid", "camera"] = "grid"
    depth: int = Field(default=2, ge=1, le=8)


class ErrorOut(BaseModel):
    detail: str | list | dict
