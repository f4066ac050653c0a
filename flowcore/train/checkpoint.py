"""Checkpoints: atomic saves and loads that refuse what they cannot trust.

A checkpoint is a ``torch.save`` dict with ``format`` = CHECKPOINT_FORMAT, the model config
(as a dict), the model state, and for training runs the optimiser state, the step and the
full train config. Loading checks, in order, and names what failed: the file exists and
unpickles (a truncated file does not), it is one of ours (``format``), it was made for the
expected configuration, and every weight is finite.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from flowcore.config_io import from_dict, to_dict
from flowcore.errors import FlowvizError
from flowcore.fileio import atomic_write_bytes
from flowcore.model.config import ModelConfig
from flowcore.model.memory import check_model_memory

CHECKPOINT_FORMAT = "flowviz-checkpoint-v1"


class CheckpointError(FlowvizError):
    """A checkpoint that cannot be used, with the reason."""


@dataclass(frozen=True)
class LoadedCheckpoint:
    model_config: ModelConfig
    model_state: dict[str, torch.Tensor]
    extra: dict[str, Any]
    path: Path
    sha256: str


def save_checkpoint(
    path: str | Path,
    model: torch.nn.Module,
    model_config: ModelConfig,
    *,
    half: bool = False,
    **extra: Any,
) -> Path:
    """Write a checkpoint atomically (temp file + rename); ``half`` stores weights as float16."""
    state = {k: v.detach().cpu() for k, v in _unwrap(model).state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    payload = {
        "format": CHECKPOINT_FORMAT,
        "model_config": to_dict(model_config),
        "model_state": state,
        **extra,
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    return atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(
    path: str | Path, *, expect_model: ModelConfig | None = None
) -> LoadedCheckpoint:
    """Load and validate; raises CheckpointError saying which check failed."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file does not exist")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(
            f"{path}: cannot be read ({exc.strerror or type(exc).__name__})"
        ) from None
    try:
        payload = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, pickle of something else, random bytes
        raise CheckpointError(
            f"{path}: not a readable checkpoint (truncated or corrupt?): {type(exc).__name__}"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: not a flowviz checkpoint (missing format tag {CHECKPOINT_FORMAT!r})"
        )
    try:
        model_config = from_dict(ModelConfig, payload["model_config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: model config in checkpoint is invalid: {exc}") from None
    try:
        check_model_memory(model_config)  # before anything is built from it
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    if expect_model is not None and model_config != expect_model:
        diff = {
            k: (v, getattr(expect_model, k))
            for k, v in to_dict(model_config).items()
            if to_dict(expect_model).get(k) != v
        }
        raise CheckpointError(
            f"{path}: checkpoint is for another model configuration: {diff} (checkpoint, expected)"
        )
    state = payload.get("model_state")
    if not isinstance(state, dict) or not state:
        raise CheckpointError(f"{path}: checkpoint has no model weights")
    check_tensor_dict(path, "model_state", state)
    check_extra(path, payload)
    bad = [
        k
        for k, v in state.items()
        if torch.is_tensor(v) and v.is_floating_point() and not torch.isfinite(v).all()
    ]
    if bad:
        raise CheckpointError(
            f"{path}: checkpoint has non-finite (NaN/inf) weights in {bad[:3]}{'...' if len(bad) > 3 else ''}"
        )
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    extra = {k: v for k, v in payload.items() if k not in ("format", "model_config", "model_state")}
    return LoadedCheckpoint(model_config, state, extra, path, hashlib.sha256(raw).hexdigest())


def check_tensor_dict(path: Path, what: str, state: dict) -> None:
    """CheckpointError unless ``state`` maps strings to tensors (a crafted file may hold
    ``{"a": 1}``, which unpickles under ``weights_only`` and then fails as an int)."""
    for k, v in state.items():
        if not isinstance(k, str):
            raise CheckpointError(f"{path}: {what} has a key that is not a name: {k!r}"[:200])
        if not torch.is_tensor(v):
            raise CheckpointError(
                f"{path}: {what}[{k!r}] is not a tensor but {type(v).__name__}"[:200]
            )


def check_extra(path: Path, payload: dict) -> None:
    """CheckpointError for a recorded field of the wrong type or range (``crop_cells``,
    ``step``, ``name``, ``optimizer``, ``input_blur_sigma_cells``), so that no later use of
    it fails."""
    crop = payload.get("crop_cells")
    if crop is not None and (isinstance(crop, bool) or not isinstance(crop, int) or crop < 16):
        raise CheckpointError(
            f"{path}: crop_cells in checkpoint must be an int >= 16 or None, got {crop!r}"[:200]
        )
    step = payload.get("step")
    if step is not None and (isinstance(step, bool) or not isinstance(step, int) or step < 0):
        raise CheckpointError(f"{path}: step in checkpoint must be an int >= 0, got {step!r}"[:200])
    name = payload.get("name")
    if name is not None and not isinstance(name, str):
        raise CheckpointError(f"{path}: name in checkpoint must be a string, got {name!r}"[:200])
    blur = payload.get("input_blur_sigma_cells")
    if blur is not None and (
        isinstance(blur, bool) or not isinstance(blur, (int, float)) or not 0 <= blur <= 16
    ):
        raise CheckpointError(
            f"{path}: input_blur_sigma_cells in checkpoint must be a number of cells in "
            f"[0, 16], got {blur!r}"[:200]
        )
    opt = payload.get("optimizer")
    if opt is not None and not (
        isinstance(opt, dict) and isinstance(opt.get("state"), dict) and "param_groups" in opt
    ):
        raise CheckpointError(f"{path}: optimiser state in checkpoint is malformed")


def load_model(
    path: str | Path, *, expect_model: ModelConfig | None = None
) -> tuple[torch.nn.Module, LoadedCheckpoint]:
    """Build the network of a checkpoint and load its weights (strict: every key must match)."""
    from flowcore.model import build_model

    ckpt = load_checkpoint(path, expect_model=expect_model)
    model = build_model(ckpt.model_config)
    try:
        model.load_state_dict(ckpt.model_state, strict=True)
    except (RuntimeError, TypeError, ValueError) as exc:
        first = str(exc).splitlines()[0]
        raise CheckpointError(f"{path}: weights do not fit the network: {first}") from None
    model.eval()
    return model, ckpt


def _unwrap(model: torch.nn.Module) -> torch.nn.Module:
    return model.module if hasattr(model, "module") else model
