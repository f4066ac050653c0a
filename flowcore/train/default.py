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


def ship_checkpoint(
    run_dir: str | Path, *, checkpoint: str = "final.pt", dest_dir: Path = CHECKPOINT_DIR
) -> Path:
    """Copy a training run's weights into the package as the default checkpoint.

    Writes ``default.pt`` (float16 weights, the model config and the run's loss config, no
    optimizer state) and ``default.json`` beside it: the sha256 of ``default.pt``, the
    run's full training config, the step reached and the source file. Both atomically.
    ``python -m flowcore.train.default RUN_DIR [CHECKPOINT]`` does the same.
    """
    import hashlib

    from flowcore.fileio import atomic_write_text
    from flowcore.train.checkpoint import load_model, save_checkpoint
    from flowcore.train.config import load_train_config, train_config_to_dict

    run_dir = Path(run_dir)
    src = run_dir / checkpoint
    model, ckpt = load_model(src)
    config = load_train_config(run_dir / "config.yaml")
    if config.model != ckpt.model_config:
        raise FlowvizError(f"{src}: its model config differs from {run_dir / 'config.yaml'}")
    dest_dir.mkdir(parents=True, exist_ok=True)
    out = save_checkpoint(
        dest_dir / DEFAULT_NAME,
        model,
        ckpt.model_config,
        half=True,
        loss_config=train_config_to_dict(config)["loss"],
        step=ckpt.extra.get("step"),
        name=config.name,
        crop_cells=config.data.crop_cells,
    )
    record = {
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "source": str(src),
        "step": ckpt.extra.get("step"),
        "dtype": "float16",
        "train_config": train_config_to_dict(config),
    }
    atomic_write_text(dest_dir / "default.json", json.dumps(record, indent=2) + "\n")
    return out


if __name__ == "__main__":  # pragma: no cover - a maintainer's command
    import sys

    args = sys.argv[1:]
    if not 1 <= len(args) <= 2:
        sys.exit("usage: python -m flowcore.train.default RUN_DIR [CHECKPOINT_NAME]")
    print(ship_checkpoint(args[0], **({"checkpoint": args[1]} if len(args) == 2 else {})))
