"""Weight averaging of training snapshots (issue 16; stochastic weight averaging, Izmailov
et al. 2018).

The students of docs/campaign.md swing between snapshots 100 steps apart (twin 08 static
EPE 0.14 to 0.21 m and back): batch 4 of 160-cell windows is a noisy gradient. The mean of
several snapshots of one run sits nearer the middle of the basin they move in than any of
them. :func:`average_checkpoints` writes that mean as a checkpoint of its own, which is then
validated like any snapshot (on twin 08, never on a reported sequence).
"""

from __future__ import annotations

from pathlib import Path

import torch

from flowcore.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def average_states(states: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The element-wise mean of float tensors with the same keys and shapes (float32);
    integer tensors (counters) are taken from the last state."""
    if not states:
        raise ValueError("nothing to average: no states given")
    keys = list(states[-1])
    for i, s in enumerate(states):
        if list(s) != keys:
            raise ValueError(f"state {i} has other keys than the last one")
    out = {}
    for k in keys:
        ts = [s[k] for s in states]
        if any(t.shape != ts[-1].shape for t in ts):
            raise ValueError(f"{k}: shapes differ between states")
        if ts[-1].is_floating_point():
            out[k] = torch.stack([t.float() for t in ts]).mean(0)
        else:
            out[k] = ts[-1].clone()
    return out


def average_checkpoints(paths: list[str | Path], out: str | Path) -> Path:
    """Write the mean of the checkpoints ``paths`` (one network, one run) to ``out``.

    The extra fields (crop size, loss settings) come from the last checkpoint, with
    ``averaged_from`` (the file names and sha256 of what went in) added. Raises
    CheckpointError when a file is unreadable or the networks differ.
    """
    if len(paths) < 1:
        raise CheckpointError("average: give at least one checkpoint")
    loaded = [load_checkpoint(p) for p in paths]
    config = loaded[-1].model_config
    for c in loaded:
        if c.model_config != config:
            raise CheckpointError(f"{c.path}: another network than {loaded[-1].path}")
    try:
        state = average_states([c.model_state for c in loaded])
    except ValueError as exc:
        raise CheckpointError(f"average: {exc}") from None
    from flowcore.model import build_model

    model = build_model(config)
    model.load_state_dict(state, strict=True)
    extra = dict(loaded[-1].extra)
    extra["averaged_from"] = [{"file": c.path.name, "sha256": c.sha256} for c in loaded]
    return save_checkpoint(out, model, config, **extra)
