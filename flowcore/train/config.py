"""Training configuration: one frozen dataclass per concern, loaded strictly from YAML.

The paper's schedule (Section V-B, "Training Procedure"): batch 4, learning rate 1e-5 for
the first 21 epochs, then halved every 10 epochs, 52 epochs in all; augmentation by a random
rotation in [-10, 10] deg and translation in [-3.5, 3.5] m; Gaussian blur of every layer with
a variance that shrinks during training (Section V-A, "Preprocessing"). ``max_steps`` is the
step budget override for CPU runs: the schedule is then compressed onto that many steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flowcore.config_io import check_int, check_number, dump_yaml, from_dict, load_yaml, to_dict
from flowcore.grid.spec import GridSpec
from flowcore.losses.config import LossConfig
from flowcore.model.config import ModelConfig
from flowcore.teacher.flow import TeacherConfig

# Bounds of a sane configuration (refused at load, before any work). A learning rate
# outside them is a typo (the shipped configs use 1e-5 ... 1e-3), a batch beyond
# MAX_BATCH does not fit this machine's memory with any grid, and a seed must be a
# non-negative 64-bit int (numpy's generators refuse negative seeds).
LR_RANGE = (1e-10, 1.0)
MAX_BATCH = 1024
MAX_SEED = 2**63 - 1
MAX_THREADS = 1024
MAX_BLUR_SIGMA_CELLS = 64.0
MAX_FRAMES_PER_SEQUENCE = 1_000_000


def check_id_list(key: str, ids: tuple) -> None:
    """``ids`` a list of strings (``"09"``, a string, would read as the ids "0" and "9")."""
    if isinstance(ids, str) or not isinstance(ids, (list, tuple)):
        raise ValueError(
            f"{key}: must be a list of sequence ids, got {ids!r}"
            + (f" (write [{ids!r}] for one sequence)" if isinstance(ids, str) else "")
        )
    for i, seq in enumerate(ids):
        if not isinstance(seq, str):
            raise ValueError(f"{key}[{i}]: a sequence id is a string like '09', got {seq!r}")


def check_seq_ids(key: str, ids: tuple, *, twin: bool) -> None:
    """Each of ``ids`` a well-formed sequence id (twin: 00-21; tracking: NNNN); run when a
    config file is loaded (tests build configs around in-memory sequences of other names)."""
    import re

    from flowcore.sources import TWIN_IDS

    check_id_list(key, ids)
    for i, seq in enumerate(ids):
        if twin and seq not in TWIN_IDS:
            raise ValueError(f"{key}[{i}]: no twin sequence {seq!r}; twin ids are '00' to '21'")
        if not twin and not (isinstance(seq, str) and re.fullmatch(r"\d{4}", seq)):
            raise ValueError(f"{key}[{i}]: a tracking sequence id is 4 digits, got {seq!r}")


@dataclass(frozen=True)
class BlurConfig:
    """Gaussian blur of all layers (B). Sigma in cells, annealed linearly over training."""

    enabled: bool = True
    sigma_start_cells: float = 2.0
    sigma_end_cells: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"blur.enabled: must be a bool, got {self.enabled!r}")
        for name in ("sigma_start_cells", "sigma_end_cells"):
            check_number(f"blur.{name}", getattr(self, name), lo=0.0, hi=MAX_BLUR_SIGMA_CELLS)

    def sigma_at(self, progress: float) -> float:
        """Sigma (cells) at training progress in [0, 1]; 0 when disabled."""
        if not self.enabled:
            return 0.0
        p = min(max(progress, 0.0), 1.0)
        return self.sigma_start_cells + (self.sigma_end_cells - self.sigma_start_cells) * p


@dataclass(frozen=True)
class AugmentConfig:
    """Random SE(2) applied to both scans of a pair about the sensor (the paper's ranges)."""

    enabled: bool = True
    rotation_deg: float = 10.0
    translation_m: float = 3.5
    # Not in the paper: an extra rotation of the second scan only, uniform in +-this many
    # degrees, so that pairs show more relative rotation than KITTI's mostly straight
    # driving (mean |yaw| 0.06 deg per frame on twin 09). Without it a network trained
    # on the twin learned to shrink rotation: the yaw fitted to its flow was 0.17 x the
    # true yaw on twin 09 (docs/results.md). 0 = off (and draws no random number).
    relative_rotation_deg: float = 0.0
    # Not in the paper: an extra shift of the second grid only, a whole number of cells
    # uniform in [-n, n] per axis, so that pairs show flow across the direction of travel
    # too. Without it the stage-1 network answered a pure 5-cell shift across the rows
    # with no flow at all (docs/results.md). 0 = off (and draws no random number).
    relative_shift_cells: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"augment.enabled: must be a bool, got {self.enabled!r}")
        if (
            isinstance(self.relative_shift_cells, bool)
            or not isinstance(self.relative_shift_cells, int)
            or self.relative_shift_cells < 0
        ):
            raise ValueError(
                f"augment.relative_shift_cells must be an int >= 0, got {self.relative_shift_cells!r}"
            )
        for name in ("rotation_deg", "translation_m", "relative_rotation_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                raise ValueError(f"augment.{name} must be a number >= 0, got {v!r}")
            check_number(f"augment.{name}", v, lo=0.0)


@dataclass(frozen=True)
class DataConfig:
    """Where training pairs come from: twin sequences and, where the shared data exists,
    twin replays of KITTI tracking sequences."""

    twin_sequences: tuple[str, ...] = ("00", "01", "02", "03", "04", "05", "06", "07")
    tracking_replay: tuple[str, ...] = ()
    frames_per_sequence: int = 200
    seed: int = 0
    # Train on random crop_cells x crop_cells windows of the full grid (same window in
    # both frames) instead of the whole grid; None = the whole grid. Random rather than
    # centred windows, because a network trained only on the dense centre predicted wild
    # flow in the sparse far field at inference (measured: static EPE 1.56 m on a 60 m
    # grid, worse than zero flow's 1.0 m, after training on centred 19.2 m grids).
    crop_cells: int | None = None
    # Precompute this many samples per pair (windows, augmentations and teacher labels)
    # into a memory-mapped store before training (flowcore.train.store); 0 = prepare each
    # batch in the step. A store needs crop_cells and no proxy.
    precompute_samples_per_pair: int = 0

    def __post_init__(self) -> None:
        check_id_list("data.twin_sequences", self.twin_sequences)
        check_int("data.precompute_samples_per_pair", self.precompute_samples_per_pair, lo=0, hi=64)
        check_id_list("data.tracking_replay", self.tracking_replay)
        object.__setattr__(self, "twin_sequences", tuple(self.twin_sequences))
        object.__setattr__(self, "tracking_replay", tuple(self.tracking_replay))
        # a pair needs two frames
        check_int(
            "data.frames_per_sequence", self.frames_per_sequence, lo=2, hi=MAX_FRAMES_PER_SEQUENCE
        )
        check_int("data.seed", self.seed, lo=0, hi=MAX_SEED)
        if self.crop_cells is not None and (
            isinstance(self.crop_cells, bool)
            or not isinstance(self.crop_cells, int)
            or self.crop_cells < 16
        ):
            raise ValueError(
                f"data.crop_cells must be an int >= 16 or null, got {self.crop_cells!r}"
            )


@dataclass(frozen=True)
class ScheduleConfig:
    """Adam with the paper's step schedule; epochs are measured in passes over the pairs.

    ``weight_decay`` defaults to 0, not UnFlow's 4e-4. Adam adds it to the gradient (L2),
    and with the data-led loss weights (LossConfig) the loss gradients per parameter are
    of order 1e-5, so a decay of 4e-4 x |w| dominates and pulls the flow heads back to
    zero: measured on twin 00-07, 128 x 128 crops, id4 at width 0.5, the network still
    predicted zero flow after 300 steps with it (EPE 6.9 cells on twin 09) and had left
    zero (EPE 5.2, mean flow 2 of the true 7 cells) after 277 steps without it.
    """

    batch_size: int = 4
    lr: float = 1e-5
    lr_constant_epochs: int = 21
    lr_halve_every_epochs: int = 10
    epochs: int = 52
    max_steps: int | None = None
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    grad_clip_norm: float = 10.0

    def __post_init__(self) -> None:
        check_int("schedule.batch_size", self.batch_size, lo=1, hi=MAX_BATCH)
        check_number("schedule.lr", self.lr, lo=LR_RANGE[0], hi=LR_RANGE[1])
        check_int("schedule.lr_constant_epochs", self.lr_constant_epochs, lo=0)
        check_int("schedule.lr_halve_every_epochs", self.lr_halve_every_epochs, lo=1)
        check_int("schedule.epochs", self.epochs, lo=1)
        if self.max_steps is not None:
            check_int("schedule.max_steps", self.max_steps, lo=1)
        check_number("schedule.weight_decay", self.weight_decay, lo=0.0, hi=1.0)
        betas = tuple(self.betas)
        if len(betas) != 2:
            raise ValueError(f"schedule.betas: must be two numbers, got {self.betas!r}")
        for i, b in enumerate(betas):
            check_number(f"schedule.betas[{i}]", b, lo=0.0, hi=1.0, hi_open=True)
        object.__setattr__(self, "betas", betas)
        check_number("schedule.grad_clip_norm", self.grad_clip_norm, lo=0.0, lo_open=True)

    def lr_at(self, progress: float) -> float:
        """Learning rate at training progress in [0, 1] (fraction of ``epochs``)."""
        epoch = progress * self.epochs
        if epoch < self.lr_constant_epochs:
            return self.lr
        halvings = 1 + int((epoch - self.lr_constant_epochs) // self.lr_halve_every_epochs)
        return self.lr * 0.5**halvings


@dataclass(frozen=True)
class ProxyConfig:
    """Not in the paper: a warm start on a classical flow (:mod:`flowcore.losses.proxy`).

    The first ``steps`` steps regress OpenCV's ``method`` flow ("farneback" or "dis", the
    baselines of :mod:`flowcore.eval.baselines`, on the max-height layer) of the same
    augmented, cropped pair at Adam ``lr``, on the occupied cells where it is
    forward-backward consistent; the paper's objective takes over after. The classical
    flow is computed on the window plus ``margin_cells`` on every side (clamped to the
    grid), so that its own border effects stay outside the window. "none": off.
    """

    method: str = "none"
    steps: int = 0
    lr: float = 1e-3
    margin_cells: int = 24

    def __post_init__(self) -> None:
        if self.method not in ("none", "farneback", "dis"):
            raise ValueError(f"proxy.method must be none, farneback or dis, got {self.method!r}")
        for name in ("steps", "margin_cells"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"proxy.{name} must be an int >= 0, got {v!r}")
        if self.method == "none" and self.steps:
            raise ValueError("proxy.steps > 0 needs a proxy.method (farneback or dis)")
        check_number("proxy.lr", self.lr, lo=LR_RANGE[0], hi=LR_RANGE[1])

    @property
    def enabled(self) -> bool:
        return self.method != "none" and self.steps > 0


@dataclass(frozen=True)
class DistillConfig:
    """Not in the paper: transform-consistency distillation (:mod:`flowcore.train.distill`).

    With a ``teacher`` checkpoint (a path, or a shipped network's name: "default",
    "width05") every step also regresses, with weight ``weight``, the teacher's flow of
    the pair as it is, carried through the relative rotation and shift of ``augment``
    (relative_rotation_deg, relative_shift_cells, which the student's second grid gets)
    and through up to ``patches`` rectangles of ``patch_rows`` x ``patch_cols`` cells
    moved by up to ``patch_shift_cells``, on the cells where the teacher's warped residual
    is below ``residual_max`` (normalised layer units). The paper's objective keeps
    training on the student's pair. null teacher: off.
    """

    teacher: str | None = None
    weight: float = 1.0
    patches: int = 2
    patch_rows: tuple[int, int] = (12, 40)
    patch_cols: tuple[int, int] = (8, 20)
    patch_shift_cells: int = 8
    residual_max: float = 0.1

    def __post_init__(self) -> None:
        check_number("distill.weight", self.weight, lo=0.0)
        check_number("distill.residual_max", self.residual_max, lo=0.0, lo_open=True)
        if not (self.weight >= 0 and self.residual_max > 0):
            raise ValueError(
                f"distill.weight must be >= 0 and residual_max > 0, got {self.weight!r}, {self.residual_max!r}"
            )
        for name in ("patches", "patch_shift_cells"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"distill.{name} must be an int >= 0, got {v!r}")
        for name in ("patch_rows", "patch_cols"):
            v = tuple(getattr(self, name))
            if len(v) != 2 or not all(isinstance(x, int) and x >= 1 for x in v) or v[0] > v[1]:
                raise ValueError(f"distill.{name} must be [min, max] cells >= 1, got {v!r}")
            object.__setattr__(self, name, v)

    @property
    def enabled(self) -> bool:
        return self.teacher is not None


@dataclass(frozen=True)
class TeacherTrainConfig:
    """Not in the paper: distillation of the label-free teacher (:mod:`flowcore.teacher`,
    issue 16), after ZeroFlow. Every step also regresses, with weight ``weight``, the
    teacher's forward flow of the augmented window (KISS-ICP ego flow on static cells, one
    translation per moving cluster), as the multi-scale EPE weighted by the teacher's
    confidence; the paper's objective keeps training beside it. ``labels``: the teacher's
    thresholds (:class:`flowcore.teacher.TeacherConfig`, its defaults unless set);
    ``margin_cells``: its DIS and clusters are computed on the window plus this margin
    (clamped). ``max_motion_disagreement_m``: a pair whose odometry translation is further
    than this from the robust rigid fit of the grids' DIS flow gets no teacher label
    (:mod:`flowcore.teacher.check`; KISS-ICP reports a standstill on straight roads between
    walls); null = no check. ``mover_weight``: the teacher term weighs the label's movers
    (confident cells off the label's own rigid motion by more than ``mover_cells``,
    :mod:`flowcore.teacher.weights`) this many times; 1 = the confidence as it is."""

    enabled: bool = False
    weight: float = 1.0
    margin_cells: int = 32
    labels: TeacherConfig = field(default_factory=TeacherConfig)
    max_motion_disagreement_m: float | None = 0.25
    mover_weight: float = 1.0
    mover_cells: float = 1.0

    def __post_init__(self) -> None:
        check_number("teacher.mover_weight", self.mover_weight, lo=0.0, hi=1000.0)
        check_number("teacher.mover_cells", self.mover_cells, lo=0.0, lo_open=True, hi=100.0)
        w = self.weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (0 <= w < 1e6):
            raise ValueError(f"teacher.weight must be a number in [0, 1e6), got {w!r}")
        m = self.margin_cells
        if isinstance(m, bool) or not isinstance(m, int) or not (0 <= m <= 512):
            raise ValueError(f"teacher.margin_cells must be an int in [0, 512], got {m!r}")
        d = self.max_motion_disagreement_m
        if d is not None:
            check_number("teacher.max_motion_disagreement_m", d, lo=0.0, hi=100.0)


@dataclass(frozen=True)
class MimicConfig:
    """Not in the paper: a student learns a frozen network's flow (knowledge
    distillation, Hinton et al. 2015; :mod:`flowcore.train.mimic`). With a ``network``
    checkpoint (a path, or a shipped network's name: "default", "width05"), every step
    adds ``weight`` x
    the multi-scale EPE between the student's flows and that network's flows of the same
    (blurred) pair, both directions, every cell, each level against the same level. It
    stacks with the other terms (``teacher`` included): the student can be narrower than
    the network it copies (issue 19), and the label-free teacher keeps teaching it.
    null network: off."""

    network: str | None = None
    weight: float = 1.0

    def __post_init__(self) -> None:
        check_number("mimic.weight", self.weight, lo=0.0, hi=1e6)
        if self.network is not None and (not isinstance(self.network, str) or not self.network):
            raise ValueError(
                f"mimic.network must be a checkpoint path or null, got {self.network!r}"
            )

    @property
    def enabled(self) -> bool:
        return self.network is not None


@dataclass(frozen=True)
class RunConfig:
    seed: int = 0
    log_every: int = 1
    checkpoint_every: int = 50
    num_threads: int = 0  # 0: leave torch's default
    # Run the network's forward and backward passes under bfloat16 autocast (the losses
    # stay float32): "auto" where the CPU has bf16 units (flowcore.model.precision), "on",
    # "off". Measured with `flowviz bench train` on an idle AVX-512/AMX CPU: no gain over
    # fp32 on the whole default step, whose data preparation is a third of it.
    bf16: str = "off"
    # Also keep RUN_DIR/step_NNNNNN.pt every this many steps (for choosing a checkpoint
    # by validation afterwards: training on the twin is not monotonic on twin 09).
    keep_every: int | None = None
    # Start from these weights (a fresh optimiser, step 0) instead of a random init; a
    # resumed run ignores it. Relative paths are relative to the working directory;
    # "default" is the shipped network, "width05" the width-0.5 one shipped until 2026-12-24.
    init_checkpoint: str | None = None
    # Run both directions (g1 -> g2 and g2 -> g1) as one network pass of 2B pairs (the
    # same flows: the network has no batch statistics), with the shared encoder run once
    # per grid (FlowNetC.forward_pair; under DDP the 2B batch through forward); false = two
    # passes of B, the step as it was before (`flowviz bench train`'s reference).
    directions_in_one_pass: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.directions_in_one_pass, bool):
            raise ValueError(
                f"run.directions_in_one_pass must be a bool, got {self.directions_in_one_pass!r}"
            )
        if self.bf16 not in ("auto", "on", "off"):
            raise ValueError(f"run.bf16 must be auto, on or off, got {self.bf16!r}")
        check_int("run.seed", self.seed, lo=0, hi=MAX_SEED)
        check_int("run.log_every", self.log_every, lo=1)
        check_int("run.checkpoint_every", self.checkpoint_every, lo=1)
        check_int("run.num_threads", self.num_threads, lo=0, hi=MAX_THREADS)  # 0: default
        if self.keep_every is not None and (
            isinstance(self.keep_every, bool)
            or not isinstance(self.keep_every, int)
            or self.keep_every < 1
        ):
            raise ValueError(f"run.keep_every must be an int >= 1 or null, got {self.keep_every!r}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; written to ``RUN_DIR/config.yaml``."""

    name: str = "run"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    grid: GridSpec = field(default_factory=GridSpec)
    data: DataConfig = field(default_factory=DataConfig)
    blur: BlurConfig = field(default_factory=BlurConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    run: RunConfig = field(default_factory=RunConfig)
    proxy: ProxyConfig = field(default_factory=ProxyConfig)
    distill: DistillConfig = field(default_factory=DistillConfig)
    teacher: TeacherTrainConfig = field(default_factory=TeacherTrainConfig)
    mimic: MimicConfig = field(default_factory=MimicConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        if self.data.crop_cells is not None and self.data.crop_cells > self.grid.size:
            raise ValueError(
                f"data.crop_cells: {self.data.crop_cells} is larger than the grid "
                f"({self.grid.size} cells per side)"
            )
        used = [
            n
            for n, on in (
                ("distill", self.distill.enabled),
                ("proxy", self.proxy.enabled),
                ("teacher", self.teacher.enabled),
            )
            if on
        ]
        if len(used) > 1:
            raise ValueError(
                f"{' and '.join(used)} are exclusive: a run uses one extra target at most"
            )


def load_train_config(path: str | Path) -> TrainConfig:
    """Read a YAML config strictly (unknown keys anywhere are errors naming the key)."""
    from flowcore.errors import DataFormatError
    from flowcore.model.memory import check_training_memory

    data = load_yaml(path)
    try:
        config = from_dict(TrainConfig, data)
        check_seq_ids("data.twin_sequences", config.data.twin_sequences, twin=True)
        check_seq_ids("data.tracking_replay", config.data.tracking_replay, twin=False)
        crop = config.data.crop_cells or config.grid.size
        check_training_memory(config.model, batch=config.schedule.batch_size, cells=crop)
    except (TypeError, ValueError) as exc:
        raise DataFormatError(path, str(exc)) from None
    return config


def train_config_to_dict(config: TrainConfig) -> dict[str, Any]:
    return to_dict(config)


def save_train_config(config: TrainConfig, path: str | Path) -> None:
    dump_yaml(train_config_to_dict(config), path)


def shipped_config_path(name: str) -> Path:
    """Path of a config shipped with the package, e.g. ``shipped_config_path("id3")``."""
    from flowcore.paths import PACKAGE_DIR

    p = PACKAGE_DIR / "configs" / f"{name}.yaml"
    if not p.is_file():
        raise FileNotFoundError(p)
    return p
