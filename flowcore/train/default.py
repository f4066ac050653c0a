"""The checkpoint shipped with the package (loaded when no ``--checkpoint`` is given)."""

from __future__ import annotations

import json
from pathlib import Path

from flowcore.errors import FlowvizError
from flowcore.paths import PACKAGE_DIR

CHECKPOINT_DIR = PACKAGE_DIR / "checkpoints"
DEFAULT_NAME = "default.pt"
# The networks shipped in the package, by the name a training config may give instead of a
# path (run.init_checkpoint, mimic.network, distill.teacher): "default" is the one served;
# "width05" the width-0.5 network served until 2026-12-24 (t8's mean at +-4), the start of
# the width-0.5 recipes and the network the width-0.25 students copy (docs/campaign.md).
SHIPPED_NETWORKS = {"default": DEFAULT_NAME, "width05": "width05.pt"}
# the --checkpoint help of serve, eval and extract
CHECKPOINT_HELP = (
    "a checkpoint file, or width05 (the width-0.5 network shipped until 2026-12-24); "
    "default: the shipped checkpoint"
)


def shipped_path(name: str, what: str = "checkpoint") -> Path:
    """Path of the shipped file ``name``; raises FlowvizError naming ``what`` if this build
    ships none."""
    p = CHECKPOINT_DIR / name
    if not p.is_file():
        raise FlowvizError(f"{p}: no shipped {what} in this build; pass --checkpoint")
    return p


def default_checkpoint_path() -> Path:
    """Path of the shipped checkpoint; raises FlowvizError if this build ships none."""
    return shipped_path(DEFAULT_NAME)


def named_checkpoint_path(path: str) -> str | Path:
    """A checkpoint path as given, or the shipped network a name of
    :data:`SHIPPED_NETWORKS` stands for (FlowvizError if this build ships none)."""
    name = SHIPPED_NETWORKS.get(path)
    return path if name is None else shipped_path(name)


def sha256_of(path: str | Path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_ship_record(
    shipped: Path, source: Path, step, train_config: dict, *, extra: dict | None = None
) -> Path:
    """``<shipped stem>.json`` beside a shipped float16 checkpoint: its sha256, the source
    file, the step reached and the run's full training config, and ``extra`` (e.g. the
    snapshots a weight average was made of), atomically."""
    from flowcore.fileio import atomic_write_text

    record = {
        "sha256": sha256_of(shipped),
        "source": str(source),
        "step": step,
        "dtype": "float16",
        "train_config": train_config,
        **(extra or {}),
    }
    path = shipped.with_suffix(".json")
    atomic_write_text(path, json.dumps(record, indent=2) + "\n")
    return path


def default_checkpoint_info() -> dict:
    """The record written beside the checkpoint: config, sha256, how it was trained."""
    p = CHECKPOINT_DIR / "default.json"
    return json.loads(p.read_text()) if p.is_file() else {}


def ship_checkpoint(
    run_dir: str | Path,
    *,
    checkpoint: str = "final.pt",
    dest_dir: Path = CHECKPOINT_DIR,
    tile_cells: int | None = None,
    max_displacement: int | None = None,
    input_blur_sigma_cells: float | None = None,
) -> Path:
    """Copy a training run's weights into the package as the default checkpoint.

    Writes ``default.pt`` (float16 weights, the model config and the run's loss config, no
    optimizer state) and ``default.json`` beside it: the sha256 of ``default.pt``, the
    run's full training config, the step reached and the source file. Both atomically.
    ``tile_cells``: the inference tile chosen on validation, stored in the checkpoint
    (``FlowPipeline.from_checkpoint`` uses it; None: the window + 16 rule).
    ``max_displacement``: ship the network with its correlation window narrowed to this
    many conv3 cells (:func:`flowcore.model.surgery.narrow_correlation`; recorded as
    ``correlation_narrowed_from`` in the record). ``input_blur_sigma_cells``: the blur
    the pipeline gives the network's inputs (``FlowPipeline.input_blur_sigma_cells``;
    normally the run's final ``blur.sigma_end_cells``, chosen on validation); None: none.
    ``python -m flowcore.train.default RUN_DIR [CHECKPOINT]`` does the same.
    """
    from flowcore.train.checkpoint import load_model, save_checkpoint
    from flowcore.train.config import load_train_config, train_config_to_dict

    run_dir = Path(run_dir)
    src = run_dir / checkpoint
    model, ckpt = load_model(src)
    config = load_train_config(run_dir / "config.yaml")
    if config.model != ckpt.model_config:
        raise FlowvizError(f"{src}: its model config differs from {run_dir / 'config.yaml'}")
    model_config = ckpt.model_config
    record_extra = {k: ckpt.extra[k] for k in ("averaged_from",) if k in ckpt.extra}
    if max_displacement is not None and max_displacement != model_config.max_displacement:
        import dataclasses

        from flowcore.model import build_model
        from flowcore.model.surgery import narrow_correlation

        narrow = dataclasses.replace(model_config, max_displacement=int(max_displacement))
        state = narrow_correlation(model.state_dict(), model_config, narrow)
        model = build_model(narrow)
        model.load_state_dict(state)
        record_extra["correlation_narrowed_from"] = model_config.max_displacement
        model_config = narrow
    dest_dir.mkdir(parents=True, exist_ok=True)
    out = save_checkpoint(
        dest_dir / DEFAULT_NAME,
        model,
        model_config,
        half=True,
        loss_config=train_config_to_dict(config)["loss"],
        step=ckpt.extra.get("step"),
        name=config.name,
        crop_cells=config.data.crop_cells,
        **({"tile_cells": int(tile_cells)} if tile_cells else {}),
        **(
            {"input_blur_sigma_cells": float(input_blur_sigma_cells)}
            if input_blur_sigma_cells
            else {}
        ),
    )
    if tile_cells:
        record_extra["tile_cells"] = int(tile_cells)
    if input_blur_sigma_cells:
        record_extra["input_blur_sigma_cells"] = float(input_blur_sigma_cells)
    write_ship_record(
        out, src, ckpt.extra.get("step"), train_config_to_dict(config), extra=record_extra
    )
    return out


if __name__ == "__main__":  # pragma: no cover - a maintainer's command
    import argparse

    ap = argparse.ArgumentParser(prog="python -m flowcore.train.default")
    ap.add_argument("run_dir")
    ap.add_argument("checkpoint", nargs="?", default="final.pt")
    ap.add_argument("--tile-cells", type=int, default=None)
    ap.add_argument("--max-displacement", type=int, default=None)
    ap.add_argument("--input-blur", type=float, default=None, metavar="SIGMA_CELLS")
    a = ap.parse_args()
    print(
        ship_checkpoint(
            a.run_dir,
            checkpoint=a.checkpoint,
            tile_cells=a.tile_cells,
            max_displacement=a.max_displacement,
            input_blur_sigma_cells=a.input_blur,
        )
    )
