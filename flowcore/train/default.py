"""The checkpoint shipped with the package (loaded when no ``--checkpoint`` is given)."""

from __future__ import annotations

import json
from pathlib import Path

from flowcore.errors import FlowvizError
from flowcore.paths import PACKAGE_DIR

CHECKPOINT_DIR = PACKAGE_DIR / "checkpoints"
DEFAULT_NAME = "default.pt"


def default_checkpoint_path() -> Path:
    """Path of the shipped checkpoint; raises FlowvizError if this build ships none."""
    p = CHECKPOINT_DIR / DEFAULT_NAME
    if not p.is_file():
        raise FlowvizError(f"{p}: no shipped checkpoint in this build; pass --checkpoint")
    return p


def default_checkpoint_info() -> dict:
    """The record written beside the checkpoint: config, sha256, how it was trained."""
    p = CHECKPOINT_DIR / "default.json"
    return json.loads(p.read_text()) if p.is_file() else {}
