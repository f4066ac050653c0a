"""finetune_pair's fault handling: a loss spike is rolled back to the last good weights."""

from __future__ import annotations

import dataclasses

import torch
from toy_sequence import ToySequence

import flowcore.train.finetune as core
from flowcore.grid.spec import GridSpec
from flowcore.losses import LossConfig
from flowcore.model import ModelConfig
from flowcore.model.flownetc import init_weights
from flowcore.pipeline import FlowPipeline


def _pipeline(**kwargs) -> FlowPipeline:
    """A quarter-width id4 on a 128-cell grid with small non-zero flow heads."""
    pipe = FlowPipeline.untrained(
        ModelConfig(width_mult=0.25, reduced_field=True),
        spec=GridSpec(extent_m=19.2),
        seed=0,
        **kwargs,
    )
    init_weights(pipe.model, leaky_slope=0.1, head_gain=0.1)
    return pipe


def test_a_loss_spike_is_rolled_back_and_reported(monkeypatch):
    pipe = _pipeline()
    seq = ToySequence(3)
    original = core.compute_losses
    calls = {"n": 0}

    def spiking(*args, **kwargs):
        out = original(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] >= 3:  # before, step 1's loss, then the check after step 1 spikes
            out = dataclasses.replace(out, total=out.total * 1000.0)
        return out

    monkeypatch.setattr(core, "compute_losses", spiking)
    weights_before = {k: v.clone() for k, v in pipe.model.state_dict().items()}
    report = core.finetune_pair(
        pipe.model,
        seq.frame(0),
        seq.frame(1),
        pipeline=pipe,
        loss_config=LossConfig(),
        steps=3,
        lr=1e-3,
    )
    assert report.rolled_back and "loss spike" in report.reason and report.steps_done == 0
    after = pipe.model.state_dict()
    assert all(torch.equal(weights_before[k], after[k]) for k in weights_before)


def test_a_tiled_pipeline_finetunes_on_its_tiles(monkeypatch):
    """With tiles, the loss sees the batch of tiles (as inference runs), on a tile spec."""
    pipe = _pipeline(tile_cells=64)
    seq = ToySequence(3)
    original = core.compute_losses
    seen = []

    def recording(grid_1, *args, spec, **kwargs):
        seen.append((tuple(grid_1.shape), spec.shape))
        return original(grid_1, *args, spec=spec, **kwargs)

    monkeypatch.setattr(core, "compute_losses", recording)
    before = {k: v.clone() for k, v in pipe.model.state_dict().items()}
    report = core.finetune_pair(
        pipe.model,
        seq.frame(0),
        seq.frame(1),
        pipeline=pipe,
        loss_config=LossConfig(),
        steps=2,
        lr=1e-3,
    )
    assert report.steps_done == 2 and not report.rolled_back
    # 128 cells in 64-cell tiles overlapping by >= 16: 3 x 3 tiles, each on a 64-cell spec
    assert seen and all(shape == (9, 5, 64, 64) and s == (64, 64) for shape, s in seen)
    assert any(not torch.equal(v, pipe.model.state_dict()[k]) for k, v in before.items())
