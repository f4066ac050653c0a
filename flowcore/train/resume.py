"""What ``flowviz train`` checks and records when it starts on a run folder.

- Stale temp files: a process killed inside an atomic write (:mod:`flowcore.fileio`)
  leaves ``.NAME.tmp-XXXX`` beside ``NAME``; nothing reads them, and they are removed
  when a run starts on the folder.
- A resumed run must use the config it was started with (``RUN_DIR/config.yaml``): a
  changed learning rate would otherwise run on while ``config.yaml`` claimed the new
  value for the whole run. A different config is refused, naming every changed key;
  with ``--force`` it is used, and ``RUN_DIR/resume_log.jsonl`` records the step, the
  changes and that they were forced (one JSON object per resume).
- Optimiser state: resuming needs the checkpoint's optimiser state and step.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from flowcore.errors import FlowvizError
from flowcore.train.checkpoint import CheckpointError, LoadedCheckpoint

RESUME_LOG = "resume_log.jsonl"
# The files an atomic write in a run folder may leave half-written (fileio's prefix).
_RUN_FILES = ("checkpoint.pt", "final.pt", "config.yaml", "train_log.jsonl", "step_*.pt")


def remove_stale_temp_files(out_dir: str | Path) -> list[Path]:
    """Delete ``.NAME.tmp-*`` left by a killed atomic write of a run file; returns them."""
    out_dir = Path(out_dir)
    removed: list[Path] = []
    if not out_dir.is_dir():
        return removed
    for name in _RUN_FILES:
        for tmp in out_dir.glob(f".{name}.tmp-*"):
            try:
                tmp.unlink()
            except FileNotFoundError:
                continue  # another rank removed it
            except OSError as exc:
                raise FlowvizError(
                    f"{tmp}: stale temp file cannot be removed ({exc.strerror})"
                ) from None
            removed.append(tmp)
    return removed


def config_changes(old: Any, new: Any, prefix: str = "") -> dict[str, list[Any]]:
    """``{"schedule.lr": [old, new], ...}`` for every key whose value differs."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: dict[str, list[Any]] = {}
        for k in list(old) + [k for k in new if k not in old]:
            key = f"{prefix}.{k}" if prefix else str(k)
            out.update(config_changes(old.get(k), new.get(k), key))
        return out
    if isinstance(old, (list, tuple)) and isinstance(new, (list, tuple)):
        old, new = list(old), list(new)
    return {} if old == new else {prefix: [old, new]}


# Keys a resumed run does not use: the weights a run started from (run.init_checkpoint)
# are in its checkpoint already.
IGNORED_ON_RESUME = ("run.init_checkpoint",)


def saved_config(out_dir: str | Path, load: Callable[[Path], Any]) -> dict[str, Any] | None:
    """``RUN_DIR/config.yaml`` as a full dict (``load`` fills in the defaults of keys an
    older version did not write); the raw mapping if ``load`` refuses it; None if absent."""
    from flowcore.config_io import load_yaml, to_dict
    from flowcore.errors import DataFormatError

    saved = Path(out_dir) / "config.yaml"
    if not saved.exists():
        return None
    try:
        return to_dict(load(saved))
    except DataFormatError:
        return load_yaml(saved)


def check_resume_config(
    out_dir: str | Path, new_config: dict[str, Any], *, force: bool, load: Callable[[Path], Any]
) -> dict[str, list[Any]]:
    """Compare ``new_config`` (a config as a dict) with ``RUN_DIR/config.yaml``.

    Returns the changes (empty when equal, or when the folder has no config.yaml),
    leaving out :data:`IGNORED_ON_RESUME`. Raises FlowvizError naming them unless ``force``.
    """
    saved = Path(out_dir) / "config.yaml"
    old = saved_config(out_dir, load)
    if old is None:
        return {}
    changes = config_changes(old, new_config)
    for key in IGNORED_ON_RESUME:
        changes.pop(key, None)
    if changes and not force:
        shown = "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in list(changes.items())[:6])
        more = f" and {len(changes) - 6} more" if len(changes) > 6 else ""
        raise FlowvizError(
            f"{saved}: --resume with a different config ({shown}{more}); pass --force to "
            "resume with it anyway (the change is recorded in resume_log.jsonl)"
        )
    return changes


def record_resume(
    out_dir: str | Path, *, step: int, changes: dict[str, list[Any]], forced: bool
) -> None:
    """Append one resume record to ``RUN_DIR/resume_log.jsonl``."""
    rec = {
        "event": "resume",
        "step": int(step),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "forced": bool(forced),
        "config_changes": changes,
    }
    with open(Path(out_dir) / RESUME_LOG, "a") as f:
        f.write(json.dumps(rec, default=str) + "\n")


def resume_state(ckpt: LoadedCheckpoint, optimizers: dict[str, torch.optim.Optimizer]) -> int:
    """Load each optimiser's state (``{extra key: optimiser}``) and return the step.

    Raises CheckpointError for a checkpoint without them (a final or snapshot
    checkpoint holds weights only) or with state that does not fit.
    """
    path = ckpt.path
    missing = [k for k in (*optimizers, "step") if k not in ckpt.extra]
    if missing:
        raise CheckpointError(
            f"{path}: cannot resume from it: no {' or '.join(missing)} in the checkpoint "
            "(final.pt and step_*.pt snapshots hold weights only)"
        )
    for key, opt in optimizers.items():
        try:
            opt.load_state_dict(ckpt.extra[key])
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
            first = (str(exc).splitlines() or [type(exc).__name__])[0][:160]
            raise CheckpointError(
                f"{path}: optimiser state {key!r} does not fit the network: {first}"
            ) from None
    return int(ckpt.extra["step"])
