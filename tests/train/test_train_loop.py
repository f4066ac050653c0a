"""The training loop: every loss term logged, resume equals an uninterrupted run, a run
killed mid-step resumes to the same weights, checkpoints are refused when untrustworthy."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from toy_sequence import ToySequence

from flowcore.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from flowcore.train.config import load_train_config
from flowcore.train.data import PairSource
from flowcore.train.loop import parameter_sha256, train

TINY = Path(__file__).with_name("tiny.yaml")


def _source(config):
    return PairSource(config.data, config.grid, augment=config.augment, sequences=[ToySequence(6)])


@pytest.fixture(scope="module")
def config():
    return load_train_config(TINY)


def test_log_has_every_term_and_config_is_written(tmp_path, config):
    summary = train(config, tmp_path, steps=2, progress=False, source=_source(config))
    lines = [json.loads(x) for x in (tmp_path / "train_log.jsonl").read_text().splitlines()]
    assert [x["step"] for x in lines] == [1, 2]
    for key in ("loss", "data", "motion", "spatial", "mask_reg", "lr", "blur_sigma_cells"):
        assert key in lines[0]
    assert (tmp_path / "config.yaml").is_file() and load_train_config(
        tmp_path / "config.yaml"
    ) == config
    assert summary.final_checkpoint.is_file()


def test_resume_matches_uninterrupted(tmp_path, config):
    full = train(config, tmp_path / "a", steps=4, progress=False, source=_source(config))
    part = train(
        config, tmp_path / "b", steps=4, stop_after=2, progress=False, source=_source(config)
    )
    assert part.steps_done == 2 and part.final_checkpoint is None
    resumed = train(
        config, tmp_path / "b", steps=4, resume=True, progress=False, source=_source(config)
    )
    assert resumed.steps_done == 2
    assert resumed.final_params_sha256 == full.final_params_sha256
    log = [
        json.loads(x)["step"] for x in (tmp_path / "b" / "train_log.jsonl").read_text().splitlines()
    ]
    assert log == [1, 2, 3, 4]


KILL_SCRIPT = """
import sys, time
sys.path.insert(0, {here!r})
from toy_sequence import ToySequence
from flowcore.train.config import load_train_config
from flowcore.train.data import PairSource
from flowcore.train.loop import train
c = load_train_config({tiny!r})
src = PairSource(c.data, c.grid, augment=c.augment, sequences=[ToySequence(6)])
train(c, {out!r}, steps=int(sys.argv[1]), resume=True, progress=False, source=src)
"""


@pytest.mark.slow
def test_sigkill_mid_run_resumes_to_same_weights(tmp_path, config):
    out = tmp_path / "killed"
    script = tmp_path / "run.py"
    script.write_text(
        KILL_SCRIPT.format(here=str(Path(__file__).parent), tiny=str(TINY), out=str(out))
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, str(script), "6"], env=env)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "checkpoint.pt").exists():
        time.sleep(0.05)
    time.sleep(0.3)  # somewhere inside the next step
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (out / "checkpoint.pt").exists()
    load_checkpoint(out / "checkpoint.pt")  # what the kill left is a whole checkpoint
    subprocess.run([sys.executable, str(script), "6"], env=env, check=True, timeout=300)
    full = train(config, tmp_path / "full", steps=6, progress=False, source=_source(config))
    resumed = load_checkpoint(out / "final.pt")
    ref = load_checkpoint(tmp_path / "full" / "final.pt")
    for k, v in ref.model_state.items():
        assert torch.equal(v, resumed.model_state[k]), k
    assert full.steps_done == 6


def test_checkpoint_refusals(tmp_path, config):
    from flowcore.model import build_model

    model = build_model(config.model)
    good = save_checkpoint(tmp_path / "good.pt", model, config.model)
    assert parameter_sha256(model)
    (tmp_path / "trunc.pt").write_bytes(good.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(tmp_path / "trunc.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a flowviz checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    import dataclasses

    other = dataclasses.replace(config.model, width_mult=0.5)
    with pytest.raises(CheckpointError, match="another model configuration"):
        load_checkpoint(good, expect_model=other)
    with torch.no_grad():
        next(model.parameters()).fill_(float("nan"))
    save_checkpoint(tmp_path / "nan.pt", model, config.model)
    with pytest.raises(CheckpointError, match="non-finite"):
        load_checkpoint(tmp_path / "nan.pt")


def test_cli_refuses_to_overwrite_a_run_and_unknown_config_keys(tmp_path):
    from flowcore.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nmodel: {widht_mult: 0.5}\n")
    assert main(["train", "--config", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert main(["train", "--config", "no_such_config", "--out", str(tmp_path / "r")]) == 2
    (tmp_path / "r2").mkdir()
    (tmp_path / "r2" / "checkpoint.pt").write_bytes(b"x")
    assert main(["train", "--config", str(TINY), "--out", str(tmp_path / "r2")]) == 2


def test_shipped_configs_load_and_differ_as_table_one():
    from flowcore.train.config import shipped_config_path

    cfgs = {i: load_train_config(shipped_config_path(f"id{i}")) for i in range(1, 6)}
    assert not cfgs[1].blur.enabled and cfgs[2].blur.enabled
    assert not cfgs[2].loss.use_motion and cfgs[3].loss.use_motion
    assert not cfgs[3].model.reduced_field and cfgs[4].model.reduced_field
    assert not cfgs[4].model.half_res and cfgs[5].model.half_res
    assert (
        cfgs[1].schedule.lr == 1e-5
        and cfgs[1].schedule.epochs == 52
        and cfgs[1].schedule.batch_size == 4
    )


def test_random_crops_are_windows_of_the_full_grid_shared_by_both_frames(tmp_path, config):
    from dataclasses import replace

    import numpy as np

    full = _source(config)
    cropped = PairSource(
        replace(config.data, crop_cells=48),
        config.grid,
        augment=config.augment,
        sequences=[ToySequence(6)],
    )
    g1, g2, o1, o2 = cropped.batch(0, batch_size=2, seed=0)
    assert tuple(g1.shape[-2:]) == tuple(g2.shape[-2:]) == (48, 48) and o1.shape[-2:] == (48, 48)
    # each sample is the same window of both frames' full grids (found by search)
    f1, f2, _, _ = full.batch(0, batch_size=2, seed=0)
    for b in range(2):
        hits = [
            (r, c)
            for r in range(f1.shape[-2] - 47)
            for c in range(f1.shape[-1] - 47)
            if torch.equal(f1[b, :, r : r + 48, c : c + 48], g1[b])
            and torch.equal(f2[b, :, r : r + 48, c : c + 48], g2[b])
        ]
        assert hits, b
    # and training runs on the crops
    summary = train(
        replace(config, data=replace(config.data, crop_cells=48)),
        tmp_path,
        steps=1,
        progress=False,
        source=cropped,
    )
    assert summary.steps_done == 1 and np.isfinite(
        summary.last_terms["total"] if "total" in summary.last_terms else summary.last_terms["data"]
    )
    assert summary.final_params_sha256 != summary.initial_params_sha256
    with pytest.raises(ValueError, match="crop_cells"):
        PairSource(replace(config.data, crop_cells=4096), config.grid, sequences=[ToySequence(6)])


def test_ship_checkpoint_writes_half_weights_with_a_record(tmp_path, config):
    import hashlib

    from flowcore.pipeline import FlowPipeline
    from flowcore.train.default import ship_checkpoint

    run = tmp_path / "run"
    train(config, run, steps=2, progress=False, source=_source(config))
    dest = tmp_path / "pkg"
    out = ship_checkpoint(run, dest_dir=dest)
    record = json.loads((dest / "default.json").read_text())
    assert record["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    assert record["step"] == 2 and record["train_config"]["name"] == config.name
    raw = torch.load(out, map_location="cpu", weights_only=True)
    assert all(
        v.dtype == torch.float16 for v in raw["model_state"].values() if v.is_floating_point()
    )
    assert "optimizer" not in raw and "optimizer" not in load_checkpoint(out).extra
    pipe = FlowPipeline.from_checkpoint(out)  # loads on CPU, float32 weights
    assert pipe.loss_config == config.loss
    assert next(pipe.model.parameters()).dtype == torch.float32
    # the inference tile chosen on validation travels with the shipped weights
    tiled = ship_checkpoint(run, dest_dir=tmp_path / "pkg2", tile_cells=64)
    assert FlowPipeline.from_checkpoint(tiled).tile_cells == 64
    assert FlowPipeline.from_checkpoint(tiled, tile_cells=None).tile_cells is None


def test_ship_checkpoint_narrows_the_correlation_window(tmp_path, config):
    import dataclasses

    from flowcore.model.surgery import CONV3_1_WEIGHT, kept_displacement_channels
    from flowcore.train.default import ship_checkpoint

    wide_cfg = dataclasses.replace(
        config, model=dataclasses.replace(config.model, max_displacement=8)
    )
    run = tmp_path / "run"
    train(wide_cfg, run, steps=1, progress=False, source=_source(wide_cfg))
    out = ship_checkpoint(run, dest_dir=tmp_path / "pkg", max_displacement=4)
    shipped = load_checkpoint(out)
    wide = load_checkpoint(run / "final.pt")
    assert shipped.model_config == dataclasses.replace(wide_cfg.model, max_displacement=4)
    record = json.loads((tmp_path / "pkg" / "default.json").read_text())
    assert record["correlation_narrowed_from"] == 8
    idx = kept_displacement_channels(wide.model_config, shipped.model_config)
    w_wide, w_narrow = wide.model_state[CONV3_1_WEIGHT], shipped.model_state[CONV3_1_WEIGHT]
    redir = w_wide.shape[1] - wide.model_config.corr_channels
    kept = torch.cat([w_wide[:, :redir], w_wide[:, redir:][:, idx]], 1)
    assert torch.equal(w_narrow, kept.half().float())
