"""Online finetuning on one frame pair (the app's "Finetune step").

K Adam steps on the current pair with the current loss weights. Weights are snapshotted
before every step; a step whose loss is non-finite, or whose loss exceeds ``spike_factor``
times the loss before finetuning, is undone (the model goes back to the last good weights)
and the run stops with ``rolled_back`` set and the reason. The caller's checkpoint file is
never touched: this works on the in-memory model only.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from flowcore.frame import Frame
from flowcore.grid.spec import GridSpec
from flowcore.losses import LossConfig, compute_losses
from flowcore.model.tiling import split_tiles
from flowcore.train.blur import blur_layers


@dataclass
class FinetuneReport:
    """Loss terms (floats) before the first and after the last kept step, and per-step terms."""

    terms_before: dict[str, float]
    terms_after: dict[str, float]
    curve: list[dict[str, float]] = field(default_factory=list)
    steps_done: int = 0
    rolled_back: bool = False
    reason: str | None = None


def _terms(result) -> dict[str, float]:
    return {"total": float(result.total.detach())} | {
        k: float(v.detach()) for k, v in result.terms.items()
    }


def finetune_pair(
    model: torch.nn.Module,
    frame_1: Frame,
    frame_2: Frame,
    *,
    pipeline,
    loss_config: LossConfig,
    steps: int = 5,
    lr: float = 1e-5,
    sigma_cells: float = 0.0,
    spike_factor: float = 10.0,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    on_phase: Callable[[int, str], None] | None = None,
) -> FinetuneReport:
    """Run ``steps`` optimiser steps of ``model`` on the pair (both directions, batch 1).

    ``pipeline`` (a :class:`flowcore.pipeline.FlowPipeline`) supplies the gridding, the
    grid spec and the tiles, so that the pair is seen exactly as inference sees it: with
    ``pipeline.tile_cells`` set, the loss is over the batch of tiles (each with its own
    rigid fit, as in training on windows). The reported terms are then those of the tiles.
    ``on_phase(step, name)`` is told what starts next (step 0: "loss before"; step k >= 1:
    "forward + backward", then "loss after"), so a caller can show progress within a step.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    x1, occ1 = pipeline.tensors(pipeline.grids(frame_1))
    x2, occ2 = pipeline.tensors(pipeline.grids(frame_2))
    x1, x2 = blur_layers(x1, sigma_cells), blur_layers(x2, sigma_cells)
    spec = pipeline.spec
    tile = pipeline.tile_cells
    if tile is not None and max(x1.shape[-2:]) > tile:
        # the network runs on tiles at inference: train it on the same tiles, one batch
        ov = pipeline.tile_overlap_cells
        x1, x2, occ1, occ2 = (split_tiles(t, tile, ov) for t in (x1, x2, occ1, occ2))
        spec = GridSpec(extent_m=x1.shape[-1] * spec.cell_m, cell_m=spec.cell_m)

    def loss():
        fw = model(x1, x2)
        bw = model(x2, x1)
        return compute_losses(
            x1,
            x2,
            fw,
            bw,
            occupancy_1=occ1,
            occupancy_2=occ2,
            config=loss_config,
            spec=spec,
        )

    was_training = model.training
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    phase = on_phase if on_phase is not None else (lambda step, name: None)
    phase(0, "loss before")
    with torch.no_grad():
        before = _terms(loss())
    report = FinetuneReport(terms_before=before, terms_after=before)
    try:
        for k in range(steps):
            good = copy.deepcopy(model.state_dict())
            phase(k + 1, "forward + backward")
            result = loss()
            opt.zero_grad(set_to_none=True)
            if torch.isfinite(result.total):
                result.total.backward()
                grads_ok = all(
                    p.grad is None or torch.isfinite(p.grad).all() for p in model.parameters()
                )
            else:
                grads_ok = False
            if grads_ok:
                opt.step()
            phase(k + 1, "loss after")
            with torch.no_grad():
                after = _terms(loss())
            bad = None
            if not grads_ok or not all(torch.isfinite(torch.tensor(v)) for v in after.values()):
                bad = "non-finite loss or gradient"
            elif after["total"] > spike_factor * max(before["total"], 1e-12):
                bad = f"loss spike ({after['total']:.4g} > {spike_factor} x {before['total']:.4g})"
            if bad is not None:
                model.load_state_dict(good)
                report.rolled_back, report.reason = (
                    True,
                    f"step {k + 1}: {bad}; rolled back to the last good weights",
                )
                break
            report.terms_after = after
            report.curve.append({"step": k + 1, **after})
            report.steps_done = k + 1
            if on_step is not None:
                on_step(k + 1, after)
    finally:
        model.train(was_training)
    return report
