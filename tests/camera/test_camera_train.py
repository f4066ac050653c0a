"""Camera training (flowcore.camera.train): stages, resume, checkpoints, a learned shift."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from toy_camera import ToyCameraSequence

from flowcore.camera.network import (
    load_camera_checkpoint,
    network_flows,
    save_camera_checkpoint,
)
from flowcore.camera.train import reference_masks, train_camera
from flowcore.camera.train_config import (
    CameraDataConfig,
    CameraScheduleConfig,
    CameraTrainConfig,
    load_camera_train_config,
)
from flowcore.camera.train_data import CameraPairSource
from flowcore.errors import DataFormatError
from flowcore.losses.proxy import proxy_epe
from flowcore.train.checkpoint import CheckpointError
from flowcore.train.config import RunConfig


def _config(frontend=2, backend=2, joint=2, proxy=0, **sched) -> CameraTrainConfig:
    return CameraTrainConfig(
        data=CameraDataConfig(twin_sequences=("toy",), frames_per_sequence=4, crop_hw=(64, 128)),
        schedule=CameraScheduleConfig(
            batch_size=2,
            proxy_steps=proxy,
            frontend_steps=frontend,
            backend_steps=backend,
            joint_steps=joint,
            **sched,
        ),
        run=RunConfig(checkpoint_every=1, num_threads=1),
    )


def _source(config, **kw) -> CameraPairSource:
    return CameraPairSource(config.data, sequences=[ToyCameraSequence(**kw)], progress=False)


def _params(module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _same(a, b) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_stages_train_only_their_networks(tmp_path):
    cfg = _config(proxy=1)
    src = _source(cfg)
    train_camera(cfg, tmp_path, progress=False, source=src, stop_after=1)  # the proxy step
    states = []
    for k in range(2, 8):
        train_camera(cfg, tmp_path, resume=True, progress=False, source=src, stop_after=1)
        net, ckpt = load_camera_checkpoint(tmp_path / "checkpoint.pt")
        assert ckpt.extra["step"] == k
        states.append((_params(net.frontend), _params(net.backend)))
    log = [json.loads(line) for line in (tmp_path / "train_log.jsonl").read_text().splitlines()]
    stages = ["proxy"] + ["frontend"] * 2 + ["backend"] * 2 + ["joint"] * 2
    assert [r["stage"] for r in log] == stages
    assert [r["step"] for r in log] == list(range(1, 8))
    assert log[0]["proxy_epe_px"] > 0 and "census" not in log[0]
    # frontend stage: the backend stays at its initialisation
    assert _same(states[0][1], states[1][1]) and not _same(states[0][0], states[1][0])
    # backend stage: the frontend is frozen, the backend moves
    assert _same(states[1][0], states[3][0]) and not _same(states[1][1], states[3][1])
    # joint: both move
    assert not _same(states[3][0], states[5][0]) and not _same(states[3][1], states[5][1])
    assert all(np.isfinite(r["loss"]) for r in log)
    assert "motion_fw" in log[3] and log[5]["motion"] > 0 and "census" in log[5]
    assert (tmp_path / "final.pt").is_file()


def test_a_resumed_run_gives_the_uninterrupted_weights(tmp_path):
    cfg = _config(frontend=2, backend=1, joint=1)
    whole = train_camera(cfg, tmp_path / "a", progress=False, source=_source(cfg))
    part = train_camera(cfg, tmp_path / "b", progress=False, source=_source(cfg), stop_after=3)
    assert part.final_checkpoint is None and part.steps_done == 3
    rest = train_camera(cfg, tmp_path / "b", resume=True, progress=False, source=_source(cfg))
    assert rest.steps_done == 1
    assert (rest.frontend_sha256, rest.backend_sha256) == (
        whole.frontend_sha256,
        whole.backend_sha256,
    )


@pytest.mark.numerics
def test_the_frontend_learns_a_pan(tmp_path):
    """Frame i+1 is frame i shifted 3 px to the right: 40 frontend steps take the median
    forward flow from ~0 most of the way to +3. Measured 3.09 on AVX-512 and 3.58 under
    ATEN_CPU_CAPABILITY=avx2 (issue 15): 40 steps of training amplify the kernels' last
    digits, so the test asks for the error to shrink to a third of the untrained one."""
    cfg = _config(frontend=40, backend=0, joint=0, lr_frontend=1e-3)
    cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, checkpoint_every=100))
    seq = ToyCameraSequence(n_frames=6)
    src = CameraPairSource(
        dataclasses.replace(cfg.data, frames_per_sequence=6), sequences=[seq], progress=False
    )
    torch.manual_seed(0)
    from flowcore.camera.backend import MotionBackend
    from flowcore.camera.frontend import build_camera_frontend
    from flowcore.camera.network import CameraNetwork

    untrained = CameraNetwork(build_camera_frontend(cfg.model), MotionBackend(cfg.backend)).eval()
    before = np.median(network_flows(untrained, seq.image(2), seq.image(3))[0][0])
    train_camera(cfg, tmp_path, progress=False, source=src)
    net, _ = load_camera_checkpoint(tmp_path / "final.pt")
    fw, _ = network_flows(net, seq.image(2), seq.image(3))
    after = np.median(fw[0, 8:-8, 8:-8])
    assert abs(before) < 1.0
    assert abs(after - 3.0) < abs(before - 3.0) / 3.0, (before, after)
    assert abs(np.median(fw[1])) < 0.5  # no vertical flow


def test_windows_move_the_principal_point():
    cfg = _config()
    src = _source(cfg)
    img1, img2, K = src.batch(0, batch_size=3, seed=0)
    assert img1.shape == (3, 3, 64, 128) and img2.shape == img1.shape and K.shape == (3, 3, 3)
    assert 0.0 <= float(img1.min()) and float(img1.max()) <= 1.0
    full = src.K[0]
    for b in range(3):
        dc, dr = full[0, 2] - float(K[b, 0, 2]), full[1, 2] - float(K[b, 1, 2])
        assert dc == int(dc) and dr == int(dr) and 0 <= dc <= 144 - 128 and 0 <= dr <= 72 - 64
        assert float(K[b, 0, 0]) == full[0, 0]
    # deterministic in (seed, step)
    again = src.batch(0, batch_size=3, seed=0)
    assert torch.equal(again[0], img1) and torch.equal(again[2], K)
    assert not torch.equal(src.batch(1, batch_size=3, seed=0)[0], img1)


def test_reference_masks_of_a_pan_are_static_and_of_no_flow_are_one():
    flow = torch.zeros(2, 2, 40, 60)
    flow[0, 0] = 3.0  # a pure pan: every pixel on its epipolar line
    valid = torch.ones(2, 1, 40, 60)
    ref = reference_masks(flow, valid)
    assert ref.shape == (2, 1, 40, 60)
    assert float(ref[0].mean()) > 0.99
    assert torch.equal(ref[1], torch.ones(1, 40, 60))  # zero flow: no F, Zhou's target 1


def test_checkpoints_refuse_what_they_cannot_load(tmp_path):
    cfg = _config()
    from flowcore.camera.backend import MotionBackend
    from flowcore.camera.frontend import build_camera_frontend
    from flowcore.model import ModelConfig, build_model
    from flowcore.train.checkpoint import save_checkpoint

    fe, be = build_camera_frontend(cfg.model), MotionBackend(cfg.backend)
    path = save_camera_checkpoint(tmp_path / "c.pt", fe, cfg.model, be, half=True, step=7)
    net, ckpt = load_camera_checkpoint(path)
    assert ckpt.extra["step"] == 7 and net.step == 7 and len(net.sha256) == 64
    grid = save_checkpoint(tmp_path / "g.pt", build_model(ModelConfig()), ModelConfig())
    with pytest.raises(CheckpointError, match="not a camera checkpoint"):
        load_camera_checkpoint(grid)
    (tmp_path / "cut.pt").write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_camera_checkpoint(tmp_path / "cut.pt")


def test_config_is_strict_and_the_shipped_one_loads(tmp_path):
    from flowcore.train.config import shipped_config_path

    cfg = load_camera_train_config(shipped_config_path("camera_cpu"))
    assert cfg.model.in_channels == 3 and cfg.schedule.total_steps > 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("modality: camera\nschedule: {frontend_step: 3}\n")
    with pytest.raises(DataFormatError, match="frontend_step"):
        load_camera_train_config(bad)
    with pytest.raises(ValueError, match="no steps"):
        CameraScheduleConfig(frontend_steps=0, backend_steps=0, joint_steps=0)


def test_cli_trains_a_camera_config_on_the_twin(tmp_path, capsys):
    from flowcore.cli import main

    cfg = tmp_path / "cam.yaml"
    cfg.write_text(
        "modality: camera\nname: tiny\n"
        "data: {twin_sequences: ['00'], frames_per_sequence: 3, crop_hw: [64, 128]}\n"
        "schedule: {batch_size: 1, frontend_steps: 1, backend_steps: 1, joint_steps: 1}\n"
        "run: {checkpoint_every: 1, num_threads: 1}\n"
    )
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps_done"] == 3 and summary["final_checkpoint"].endswith("final.pt")
    assert load_camera_train_config(out / "config.yaml").name == "tiny"
    # shipping: float16 weights, the record beside them
    from flowcore.camera.network import ship_camera_checkpoint
    from flowcore.train.default import sha256_of

    shipped = ship_camera_checkpoint(out, dest_dir=tmp_path / "pkg")
    record = json.loads((tmp_path / "pkg" / "camera.json").read_text())
    assert record["sha256"] == sha256_of(shipped) and record["step"] == 3
    assert record["train_config"]["name"] == "tiny"
    net, ckpt = load_camera_checkpoint(shipped)
    assert (
        torch.load(shipped, weights_only=True)["backend_state"]["fc.weight"].dtype == torch.float16
    )
    assert main(["train", "--config", str(cfg), "--out", str(out)]) == 2
    assert "holds a run already" in capsys.readouterr().err
    assert (
        main(["train", "--config", str(cfg), "--out", str(tmp_path / "x"), "--device", "cuda"]) == 2
    )
    assert "CPU only" in capsys.readouterr().err


def test_proxy_targets_are_dis_of_the_pair_and_the_epe_is_in_image_pixels():
    cfg = _config(proxy=1)
    src = _source(cfg)
    fw, bw, w_fw, w_bw = src.proxy_batch(0, batch_size=2, seed=0)
    assert fw.shape == (2, 2, 64, 128) and w_fw.shape == (2, 1, 64, 128)
    inside = w_fw > 0
    assert float(inside.float().mean()) > 0.5
    # the toy pans +3 px: DIS finds it on the consistent pixels, both ways
    assert abs(float(fw[:, 0:1][inside].median()) - 3.0) < 0.3
    assert abs(float(bw[:, 0:1][w_bw > 0].median()) + 3.0) < 0.3
    # EPE of a pyramid against a constant target: exact = 0; 1 px off at every level = 1 px
    target = torch.zeros(1, 2, 64, 128)
    target[:, 0] = 3.0
    weight = torch.ones(1, 1, 64, 128)
    exact = [torch.full((1, 2, 64 // s, 128 // s), 0.0) for s in (4, 8, 16)]
    for f in exact:
        f[:, 0] = 3.0
    loss, epes = proxy_epe(exact, target, weight, (1.0, 1.0, 1.0))
    assert float(loss) == 0.0
    off = [f + torch.tensor([0.0, 1.0]).view(1, 2, 1, 1) for f in exact]
    _, epes = proxy_epe(off, target, weight, (1.0, 1.0, 1.0))
    assert [round(float(e), 5) for e in epes] == [1.0, 1.0, 1.0]
