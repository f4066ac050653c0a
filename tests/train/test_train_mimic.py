"""The mimic term: zero for a student that is the network it copies, level by level in
level pixels, gradient to the student only, and a narrower student learns from it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from toy_sequence import ToySequence

from flowcore.train.config import MimicConfig, load_train_config
from flowcore.train.data import PairSource
from flowcore.train.loop import train
from flowcore.train.mimic import mimic_epe

TINY = Path(__file__).with_name("tiny.yaml")


def _source(config):
    return PairSource(config.data, config.grid, augment=config.augment, sequences=[ToySequence(6)])


def _log(run: Path) -> list[dict]:
    return [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines()]


def test_an_offset_of_one_level_pixel_at_every_level_costs_the_pyramid_weights():
    # levels of a 64 x 64 input at strides 4, 8, 16; each student level off by one of
    # its own pixels along the columns
    network = [torch.zeros(2, 2, 64 // s, 64 // s) for s in (4, 8, 16)]
    student = []
    for s, t in zip((4, 8, 16), network, strict=True):
        f = t.clone()
        f[:, 0] = float(s)
        student.append(f.requires_grad_(True))
    loss, epes = mimic_epe(student, network, [3.0, 2.0, 1.0], (64, 64))
    assert loss.item() == pytest.approx(6.0)
    assert [e.item() for e in epes] == pytest.approx([4.0, 8.0, 16.0])  # input cells
    loss.backward()
    assert all(f.grad is not None and f.grad.abs().sum() > 0 for f in student)


def test_levels_that_do_not_match_are_refused():
    a = [torch.zeros(1, 2, 8, 8), torch.zeros(1, 2, 4, 4)]
    with pytest.raises(ValueError, match="flow levels"):
        mimic_epe(a, a[:1], [1.0, 1.0], (32, 32))
    with pytest.raises(ValueError, match="level 1"):
        mimic_epe(a, [a[0], torch.zeros(1, 2, 2, 2)], [1.0, 1.0], (32, 32))


def test_mimic_config_is_checked():
    with pytest.raises(ValueError, match="mimic.weight"):
        MimicConfig(network="default", weight=-1.0)
    with pytest.raises(ValueError, match="mimic.network"):
        MimicConfig(network="")
    assert not MimicConfig().enabled


def _network_with_large_flows(config, path: Path) -> Path:
    """A checkpoint of the tiny network whose flows are whole cells (a trained-from-init
    one gives ~0.03 cells: its flow heads start at zero)."""
    from flowcore.model import build_model
    from flowcore.train.checkpoint import save_checkpoint

    torch.manual_seed(0)
    model = build_model(config.model)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "predict" in name:
                p.normal_(0.0, 0.05)
    return save_checkpoint(path, model, config.model)


def test_student_of_itself_starts_at_zero_and_a_narrower_student_learns(tmp_path):
    config = load_train_config(TINY)
    network = _network_with_large_flows(config, tmp_path / "network.pt")
    own = dataclasses.replace(
        config,
        mimic=MimicConfig(network=str(network)),
        run=dataclasses.replace(config.run, init_checkpoint=str(network)),
    )
    train(own, tmp_path / "own", steps=1, progress=False, source=_source(own))
    first = _log(tmp_path / "own")[0]
    assert first["mimic"] == 0.0 and first["mimic_epe_cells"] == 0.0

    narrow = dataclasses.replace(
        config,
        model=dataclasses.replace(config.model, width_mult=0.125, max_displacement=4),
        mimic=MimicConfig(network=str(network), weight=1.0),
        schedule=dataclasses.replace(config.schedule, lr=1e-3),
    )
    train(narrow, tmp_path / "narrow", steps=12, progress=False, source=_source(narrow))
    log = _log(tmp_path / "narrow")
    assert all(torch.isfinite(torch.tensor(r["mimic"])) for r in log)
    early = sum(r["mimic_epe_cells"] for r in log[:3]) / 3
    late = sum(r["mimic_epe_cells"] for r in log[-3:]) / 3
    assert early > 0.3 and late < 0.8 * early  # measured: 0.48 -> 0.33 cells
