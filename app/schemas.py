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

from app.jobs import MAX_FINETUNE_STEPS, MIN_LR
from app.state import LOSS_WEIGHT_FIELDS, MAX_FPS, MIN_FPS


class Strict(BaseModel):
    # strict: ``false`` or ``"1"`` is not a number, ``1`` is not a bool (an int is a float)
    model_config = ConfigDict(extra="forbid", strict=True)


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
    runtime: str = Field(description="where the network runs: pytorch-eager, openvino, ...")
    precision: str = Field(description="the network's precision: fp32 or bf16")
    runtime_fallback: str | None = Field(
        default=None, description="why the requested runtime was not used (null: it was)"
    )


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
    camera_views: list[str] = Field(
        description="GET .../frames/{i}/camera/{view}.png views; empty without camera images"
    )
    camera_flows: list[str] = Field(
        description="flow sources of the camera views (?flow=), the default first: model "
        "(only when the server has a camera network), dis, gt (the twin only); empty "
        "without camera images"
    )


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
    reference_note: str | None = Field(
        default=None, description="why reference_T_2_from_1 is null (no poses), else null"
    )
    losses: dict[str, float | None]
    metrics: dict[str, float | None]
    metrics_note: str | None = Field(
        default=None,
        description="which metrics are absent or null for want of ground truth, and why",
    )
    timings_ms: dict[str, float | None]
    views: list[str]
    view_notes: dict[str, str] = Field(
        default_factory=dict,
        description="view name -> why the view shows no information (the occlusion mask "
        "with occlusion off: 1 everywhere)",
    )
    views_token: str = Field(
        default="",
        description="changes exactly when the pair's views do (model version, loss settings "
        "other than the weights' magnitudes): a client keeps images whose token it has",
    )
    losses_definition: str = Field(
        default="",
        description="what ``losses`` are: the objective's terms on the full-resolution flow "
        "of the whole grid, one level, weight 1 (not the finetune job's training objective)",
    )
    model_version: int


class BoxOut(BaseModel):
    centre_lidar: list[float | None]
    size_lwh: list[float | None]
    yaw_rad: float | None
    track_id: int
    cls: str


class BoxDropOut(BaseModel):
    track_id: int
    cls: str
    centre_lidar: list[float | None] = Field(description="frame i-1's lidar frame, metres")
    reason: Literal["off_grid", "no_occupied_cell", "no_cell"]
    detail: str
    cells: int = Field(description="grid cells under the box's footprint")
    occupied_cells: int = Field(description="of them, cells holding reflections")


class BoxesOut(BaseModel):
    seq: str
    frame: int
    last: list[BoxOut] = Field(description="frame i-1's labels, in frame i-1's lidar frame (blue)")
    current: list[BoxOut] = Field(description="frame i's labels, in frame i's lidar frame (red)")
    propagated: list[BoxOut] = Field(
        description="frame i-1's boxes moved by the flow, in frame i's lidar frame (green)"
    )
    dropped: list[BoxDropOut] = Field(
        default_factory=list,
        description="frame i-1's boxes NOT propagated, each with the reason (off the grid)",
    )
    notes: list[BoxDropOut] = Field(
        default_factory=list,
        description="propagated boxes moved on weak support (no occupied cell in the box: "
        "the mean flow of its empty cells; or no cell of the grid at all: not moved)",
    )


class TrackOut(BaseModel):
    frames: list[int]
    positions: list[list[float | None]] = Field(
        description="x, y, z in frame 0's lidar frame, metres"
    )
    yaw_rad: list[float | None]


class WorkOut(BaseModel):
    """A long job (app.work): a trajectory's pairs or an extraction."""

    id: str
    kind: str
    seq: str
    state: Literal["queued", "running", "done", "failed", "cancelled"]
    progress: float
    done: int
    total: int
    target: int | None
    reason: str | None
    error: str | None


class TrajectoryOut(BaseModel):
    seq: str
    frames: int
    frame: Literal["lidar_0"]
    estimated: TrackOut
    reference: TrackOut | None
    reference_note: str | None
    computed_now: int
    complete: bool
    job: WorkOut | None = None
    kiss_icp: TrackOut | None = Field(
        default=None,
        description="without reference poses: KISS-ICP's odometry on the same scans, as far "
        "as the trajectory job registered them (null with the twin or other posed data)",
    )
    kiss_icp_note: str | None = Field(
        default=None, description="why kiss_icp is null on a sequence without poses"
    )


# -- loss weights, finetune, model ------------------------------------------------------------
LossWeightsUpdate = create_model(
    "LossWeightsUpdate",
    __config__=ConfigDict(extra="forbid", strict=True),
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
    lr: FiniteFloat | None = Field(default=None, ge=MIN_LR, le=1e-2)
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
    phase: str | None = Field(
        default=None,
        description="what the job does now (preparing, loss before, step k: forward / "
        "backward / loss after); progress counts the phases, so it moves from the first",
    )
    terms_definition: str = Field(
        default="",
        description="what terms_before / terms_after are: the training objective (pyramid "
        "levels weighted by pyramid_weights, over the tiles) - not the Numbers' losses",
    )


class SaveRequest(Strict):
    path: str = Field(
        max_length=4096,
        description="a new .pt file in the save folder; never overwrites (an empty name is a "
        "422 saying so)",
    )


class SaveOut(BaseModel):
    path: str
    model_version: int


EXTRACT_MAX_DEPTH = 6
ExtractFlow = Literal["model", "gt", "dis"]
ExtractCells = Literal["occupied", "obstacles"]


class ExtractRequest(Strict):
    seq: str | None = Field(default=None, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    frame: int | None = Field(
        default=None, ge=0, le=10_000_000, description="frame i = pair (i-1, i); default current"
    )
    modality: Literal["grid", "camera"] = Field(
        default="grid",
        description="grid: the grid maps' scene flow; camera: the optical flow of image_2 "
        "(five-point levels, docs/camera_pipeline.md)",
    )
    depth: int = Field(
        default=2, ge=1, le=EXTRACT_MAX_DEPTH, description="levels incl. the ego motion"
    )
    flow: ExtractFlow | None = Field(
        default=None,
        description="model: the served network's flow (grid: the grid model; camera: the "
        "server's camera network, a 422 when it has none); gt: the twin's ground truth; dis: "
        "DIS. Default: model (grid); camera: model when the server has a camera network "
        "(GET /api/sequences/{seq} camera_flows lists it first), else dis",
    )
    cells: ExtractCells = Field(
        default="occupied",
        description="cells to explain: every occupied cell, or those >= 0.3 m above ground",
    )


class ExtractMotionOut(BaseModel):
    frame: str = Field(description="p2 = R p1 + t, frame 1's lidar frame -> frame 2's")
    R: list[list[float | None]]
    t_m: list[float | None]
    yaw_deg: float | None
    relative_to_ego: dict[str, float | None | list[float | None]] | None = Field(
        description="inv(T_level0) T_level: the motion without the ego's, in frame 1's frame"
    )


class ExtractLevelOut(BaseModel):
    level: int = Field(description="0 = ego motion (static world)")
    motion: ExtractMotionOut
    n_cells: int
    n_inliers: int
    n_candidate_cells: int
    mean_residual_cells: float | None
    mean_residual_m: float | None
    colour: str = Field(description="#rrggbb of the level in mask.png")
    gt_iou: float | None = Field(description="null without ground truth")
    gt_instance: int | None
    gt_moving: bool | None
    t_err_m: float | None
    yaw_err_deg: float | None
    centroid_err_m: float | None
    gt_static_fraction: float | None


class ExtractGtLevelOut(BaseModel):
    level: int
    target: int | None = Field(description="0 static world (level 0), agent id, or null")
    iou: float = Field(description="IoU with the target's cells (pixels)")
    recall: float = Field(description="share of the target's cells (pixels) in the level")
    matched: bool | None = Field(description="IoU >= 0.5 with a counted mover (level 0: null)")


class ExtractGtScoresOut(BaseModel):
    """The levels against the twin's ground truth, counted as ``flowviz bench extract``
    counts them (flowcore.bench.extract.level_scores)."""

    levels: list[ExtractGtLevelOut]
    n_movers: int = Field(description="ground-truth movers of at least min_gt cells (pixels)")
    n_matched: int
    recall_at_0_5: float | None = Field(alias="recall_at_0.5", serialization_alias="recall_at_0.5")
    min_gt: int

    model_config = ConfigDict(populate_by_name=True)


GT_SCORES_DOC = "the levels against ground truth (the twin only; null elsewhere)"


class ExtractOut(BaseModel):
    seq: str
    frame: int
    pair: tuple[int, int]
    modality: Literal["grid"]
    flow: ExtractFlow
    cells: ExtractCells
    depth: int
    model_version: int
    levels: list[ExtractLevelOut]
    stopped_early: bool
    stop_reason: str | None
    n_weighted_cells: int
    n_unexplained_cells: int
    mask_url: str = Field(description="PNG of the levels in their colours (frame 1's grid)")
    gt_scores: ExtractGtScoresOut | None = Field(default=None, description=GT_SCORES_DOC)


class CameraExtractMotionOut(BaseModel):
    frame: str = Field(description="p2 = R p1 + t, camera 2 of frame 1 -> camera 2 of frame 2")
    R: list[list[float | None]]
    t_unit: list[float | None] = Field(description="unit translation (monocular: no scale)")
    rotation_deg: float | None
    params_deg: dict[str, float | None] = Field(description="the backend's five parameters")
    relative_to_ego: dict[str, float | None] | None = Field(
        description="rotation of R_0^T R_k (moving levels)"
    )
    scale_m: float | None = Field(default=None, description="level 0: |t| from the poses")
    T_cam_2_from_1: list[list[float | None]] | None = Field(
        default=None, description="level 0: the ego motion scaled by scale_m (camera 2)"
    )
    T_lidar_2_from_1: list[list[float | None]] | None = Field(
        default=None, description="level 0: the same motion in the lidar frame"
    )


class CameraExtractLevelOut(BaseModel):
    level: int = Field(description="0 = ego motion (static world)")
    motion: CameraExtractMotionOut
    n_cells: int = Field(description="pixels of the level")
    n_inliers: int
    n_candidate_cells: int
    mean_residual_px: float | None = Field(description="mean epipolar error of its pixels")
    parallax_px: float | None = Field(
        description="median translational flow (small: t unobservable)"
    )
    colour: str = Field(description="#rrggbb of the level in mask.png")
    gt_iou: float | None = Field(description="null without camera ground truth")
    gt_instance: int | None
    gt_moving: bool | None
    rot_err_deg: float | None
    t_dir_err_deg: float | None
    gt_static_fraction: float | None


class CameraImageOut(BaseModel):
    width: int
    height: int
    K: list[list[float | None]] = Field(description="3x3 intrinsics of the images, pixels")
    weights: str = Field(description="which pixels the levels explain")
    scale_reference: str


class CameraExtractOut(BaseModel):
    seq: str
    frame: int
    pair: tuple[int, int]
    modality: Literal["camera"]
    flow: Literal["model", "gt", "dis"]
    cells: None = Field(default=None, description="grid only")
    depth: int
    model_version: int = Field(
        description="the served grid model's version (camera extractions do not depend on it: "
        "the camera network never changes while the server runs)"
    )
    levels: list[CameraExtractLevelOut]
    stopped_early: bool
    stop_reason: str | None
    n_weighted_cells: int = Field(description="pixels to explain")
    n_unexplained_cells: int
    mask_url: str = Field(description="PNG of the levels in their colours (frame i-1's pixels)")
    image: CameraImageOut
    gt_scores: ExtractGtScoresOut | None = Field(default=None, description=GT_SCORES_DOC)


class LegendOut(BaseModel):
    grid: dict = Field(description="extent_m, cell_m, cells per side and the orientation")
    flow_full_scale_cells: float
    flow_full_scale_m_per_frame: float
    camera_flow_full_scale_px: float
    views: dict[str, dict] = Field(
        description="per view: kind, caption, legend (its colour bar PNG), unit, min, max, "
        "ticks (pos 0..1, value), masks' zero / one meaning, note, analysis (whether it "
        "waits for the pair's analysis)"
    )
    viewer_points: dict[str, dict] = Field(description="the 3D viewer's point colourings")


class ErrorOut(BaseModel):
    detail: str | list | dict


# -- the change feed --------------------------------------------------------------------------
class ChangesOut(BaseModel):
    """GET /api/changes: the shared state every client follows, and what changed."""

    cursor: int = Field(description="pass as ?after= to wait for the next change")
    changed: list[str] = Field(
        description="kinds changed since ?after (every kind without it): current, model, "
        "weights, job, finetune_settings, work"
    )
    revisions: dict[str, int] = Field(description="the cursor of each kind's latest change")
    closing: bool = Field(description="the server is shutting down: stop polling")
    current: CurrentOut
    loss_weights: LossWeightsOut  # type: ignore[valid-type]
    finetune_settings: FinetuneSettingsOut
    model: ModelOut
    job: JobOut | None = Field(description="the newest finetune job")
    work: list[WorkOut] = Field(description="the long jobs not finished, and the newest one")
