"""Issue 18, the command line's share: bad training configs, crafted checkpoints and
resumes are refused with exit status 2 and one line naming the file and the key, before
any work (docs/reliability.md, "Training configs", "Checkpoints", "Resume").

The CLI runs in-process (``flowcore.cli.main``): an exception escaping it is the
traceback the issue found. Where a config must be refused before any work, the training
function is replaced by one that fails the test if it is ever called.
"""

from __future__ import annotations

import copy
import json
import re
import sys
from pathlib import Path

import pytest
import torch
import yaml

from flowcore.cli import main
from flowcore.errors import DataFormatError
from flowcore.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from flowcore.train.config import load_train_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "train"))
from toy_sequence import ToySequence  # noqa: E402

BASE = {
    "name": "t",
    "model": {"width_mult": 0.25, "reduced_field": True},
    "grid": {"extent_m": 19.2, "cell_m": 0.15},
    "data": {"twin_sequences": ["00"], "frames_per_sequence": 3},
    "schedule": {"batch_size": 1, "lr": 1.0e-4},
    "run": {"checkpoint_every": 1, "num_threads": 1},
}


def _config(section: str, key: str | None, value) -> dict:
    d = copy.deepcopy(BASE)
    if key is None:
        d[section] = value
    else:
        d.setdefault(section, {})[key] = value
    return d


def _one_line(err: str, command: str = "train") -> str:
    lines = [x for x in err.strip().splitlines() if x.strip()]
    assert lines, "nothing on stderr"
    assert "Traceback" not in err, err
    return lines[-1]


@pytest.fixture
def no_training(monkeypatch):
    """Fail if training starts: the config must be refused at load, before any work."""

    def refuse(*args, **kwargs):
        raise AssertionError("training started on a config that should have been refused")

    monkeypatch.setattr("flowcore.train.loop.train", refuse)
    monkeypatch.setattr("flowcore.camera.train.train_camera", refuse)


# (section, key, value, key named in the message, what the message says)
BAD_FIELDS = [
    ("schedule", "batch_size", 0, "schedule.batch_size", "must be >= 1"),
    ("schedule", "batch_size", 1.5, "schedule.batch_size", "must be an int"),
    ("schedule", "batch_size", "four", "schedule.batch_size", "must be an int"),
    ("run", "checkpoint_every", 0, "run.checkpoint_every", "must be >= 1"),
    ("run", "log_every", 0, "run.log_every", "must be >= 1"),
    ("data", "frames_per_sequence", 1, "data.frames_per_sequence", "must be >= 2"),
    ("data", "frames_per_sequence", -1, "data.frames_per_sequence", "must be >= 2"),
    ("schedule", "lr", float("nan"), "schedule.lr", "finite"),
    ("schedule", "lr", -1.0, "schedule.lr", "must be >= 1e-10"),
    ("schedule", "lr", "fast", "schedule.lr", "must be a number"),
    ("schedule", "lr", 1e30, "schedule.lr", "must be <= 1"),
    ("schedule", "lr", 5e-324, "schedule.lr", "must be >= 1e-10"),
    ("run", "seed", "abc", "run.seed", "must be an int"),
    ("data", "seed", -1, "data.seed", "must be >= 0"),
    ("model", None, [1, 2], "model", "must be a mapping"),
    ("model", "width_mult", 1000, "model", r"needs about 215 TB .*refusing to build it"),
    ("model", "max_displacement", 1000000, "model", "beyond any memory"),
    ("model", "width_mult", True, "model.width_mult", "must be a number"),
    ("blur", "sigma_start_cells", -2.0, "blur.sigma_start_cells", "must be >= 0"),
    ("blur", "enabled", "yes", "blur.enabled", "must be a bool"),
    ("run", "num_threads", -3, "run.num_threads", "must be >= 0"),
    ("data", "twin_sequences", "09", "data.twin_sequences", r"must be a list.*\['09'\]"),
    ("data", "twin_sequences", ["9"], r"data.twin_sequences\[0\]", "no twin sequence '9'"),
    ("data", "crop_cells", "big", "data.crop_cells", "must be an int"),
    ("data", "crop_cells", 512, "data.crop_cells", "larger than the grid"),
    ("grid", "cell_m", "x", "grid.cell_m", "must be a number"),
    ("grid", "cell_m", 1e-5, "grid", "cells per side"),
    ("schedule", "betas", [0.9], "schedule.betas", "2 values"),
    ("schedule", "betas", [0.9, 1.0], r"schedule.betas\[1\]", "must be < 1"),
    ("loss", "border", "x", "loss.border", "must be one of"),
    ("name", None, 7, "name", "must be a string"),
]


@pytest.mark.parametrize(
    "section,key,value,named,says", BAD_FIELDS, ids=[f"{s}.{k}={v!r}" for s, k, v, *_ in BAD_FIELDS]
)
def test_T1_bad_field_exits_2_naming_the_file_and_key(
    tmp_path, capsys, no_training, section, key, value, named, says
):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(_config(section, key, value)))
    rc = main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--no-progress"])
    line = _one_line(capsys.readouterr().err)
    assert rc == 2, line
    assert line.startswith(f"flowviz train: {cfg}: "), line
    assert re.search(rf"{named}: .*{says}", line), line
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_T1_width_mult_1000_states_the_estimate_without_allocating(tmp_path):
    cfg = tmp_path / "wide.yaml"
    cfg.write_text(yaml.safe_dump(_config("model", "width_mult", 1000)))
    with pytest.raises(DataFormatError) as info:
        load_train_config(cfg)
    msg = str(info.value)
    assert re.search(r"needs about [\d.,]+ TB to train \(1.34e\+13 parameters", msg), msg
    assert "limit of 32.0 GB" in msg


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_T2_duplicate_keys_non_utf8_and_yaml_errors_name_the_line(tmp_path, capsys, no_training):
    text = yaml.safe_dump(BASE)
    cases = [
        (_write(tmp_path, "dup.yaml", (text + "name: again\n").encode()), "key 'name' given twice"),
        (
            _write(tmp_path, "dup_nested.yaml", b"schedule: {lr: 1.0e-4, lr: 0.9}\n"),
            "key 'lr' given twice",
        ),
        (_write(tmp_path, "latin1.yaml", b"name: caf\xe9\n"), r"not UTF-8 text \(byte 0xe9"),
        (_write(tmp_path, "broken.yaml", b"name: [unclosed\n"), "not valid YAML"),
    ]
    for cfg, says in cases:
        rc = main(["train", "--config", str(cfg), "--out", str(tmp_path / "run")])
        line = _one_line(capsys.readouterr().err)
        assert rc == 2, line
        assert re.match(rf"flowviz train: {re.escape(str(cfg))}:\d+: .*{says}", line), line


def test_T2_unreadable_config_or_a_folder(tmp_path, capsys, no_training, monkeypatch):
    folder = tmp_path / "cfg.yaml"
    folder.mkdir()
    rc = main(["train", "--config", str(folder), "--out", str(tmp_path / "run")])
    line = _one_line(capsys.readouterr().err)
    assert (
        rc == 2
        and line == f"flowviz train: {folder}: config file is a folder, expected a YAML file"
    )
    # A read the OS refuses (mode 000 as a non-root user, an I/O error): as root chmod
    # cannot deny it, so the refusal is the OS's, patched in. The real chmod 000 case runs
    # in test_reliability_cli.py::test_unreadable_config_exits_2 under setpriv.
    cfg = _write(tmp_path, "ok.yaml", yaml.safe_dump(BASE).encode())
    real = Path.read_bytes

    def denied(self):
        if self == cfg:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", denied)
    rc = main(["train", "--config", str(cfg), "--out", str(tmp_path / "run")])
    line = _one_line(capsys.readouterr().err)
    assert rc == 2 and line == f"flowviz train: {cfg}: cannot be read (Permission denied)"


def test_T3_yaml_1_2_floats_are_numbers(tmp_path):
    """``lr: 1e-5`` is a float (PyYAML's YAML 1.1 reads it as the string '1e-5')."""
    cfg = _write(tmp_path, "c.yaml", yaml.safe_dump(BASE).replace("0.0001", "1e-5").encode())
    assert load_train_config(cfg).schedule.lr == 1e-5


def test_T4_every_shipped_config_loads_and_round_trips(tmp_path):
    from flowcore.camera.train_config import (
        is_camera_config,
        load_camera_train_config,
        save_camera_train_config,
    )
    from flowcore.config_io import load_yaml
    from flowcore.paths import PACKAGE_DIR
    from flowcore.train.config import save_train_config

    shipped = sorted((PACKAGE_DIR / "configs").glob("*.yaml"))
    assert len(shipped) >= 17
    for path in shipped:
        if is_camera_config(load_yaml(path)):
            config = load_camera_train_config(path)
            save_camera_train_config(config, tmp_path / path.name)
            assert load_camera_train_config(tmp_path / path.name) == config, path
        else:
            config = load_train_config(path)
            save_train_config(config, tmp_path / path.name)
            assert load_train_config(tmp_path / path.name) == config, path


def test_T5_camera_config_fields_are_checked(tmp_path, capsys, no_training):
    from flowcore.camera.train_config import load_camera_train_config
    from flowcore.train.config import shipped_config_path

    base = yaml.safe_load(shipped_config_path("camera_cpu").read_text())
    for section, key, value, says in [
        ("schedule", "batch_size", 0, "schedule.batch_size: must be >= 1"),
        ("schedule", "lr_frontend", 1e30, "schedule.lr_frontend: must be <= 1"),
        ("data", "twin_sequences", "09", "data.twin_sequences: must be a list"),
        ("data", "camera_scale", -2.0, "data.camera_scale: must be > 0"),
        ("run", "num_threads", -3, "run.num_threads: must be >= 0"),
        ("model", "width_mult", 1000, "model: this configuration needs about"),
    ]:
        d = copy.deepcopy(base)
        d[section][key] = value
        cfg = _write(tmp_path, "cam.yaml", yaml.safe_dump(d).encode())
        with pytest.raises(DataFormatError, match=re.escape(says)):
            load_camera_train_config(cfg)
        rc = main(["train", "--config", str(cfg), "--out", str(tmp_path / "run")])
        line = _one_line(capsys.readouterr().err)
        assert rc == 2 and says in line, line


# ------------------------------------------------------------------ crafted checkpoints


@pytest.fixture(scope="module")
def tiny_model():
    from flowcore.model import ModelConfig, build_model

    cfg = ModelConfig(width_mult=0.25, reduced_field=True)
    torch.manual_seed(0)
    return build_model(cfg), cfg


def _craft(tmp_path: Path, tiny_model, name: str, **changes) -> Path:
    """A checkpoint of the tiny model with payload entries replaced (after weights_only
    loading, these are plain dicts, ints and strings)."""
    model, cfg = tiny_model
    good = save_checkpoint(tmp_path / "good.pt", model, cfg, step=3, crop_cells=None)
    payload = torch.load(good, weights_only=True)
    for key, value in changes.items():
        if key == "model_config_update":
            payload["model_config"] = {**payload["model_config"], **value}
        else:
            payload[key] = value
    torch.save(payload, tmp_path / name)
    return tmp_path / name


CRAFTED = [
    ("state_int", {"model_state": {"a": 1}}, r"model_state\['a'\] is not a tensor but int"),
    (
        "width_1000",
        {"model_config_update": {"width_mult": 1000}},
        r"1.34e\+13 parameters .*more than the limit",
    ),
    (
        "displacement_1e6",
        {"model_config_update": {"max_displacement": 1000000}},
        "beyond any memory",
    ),
    ("displacement_float", {"model_config_update": {"max_displacement": 1e6}}, "must be an int"),
    ("crop_big", {"crop_cells": "big"}, "crop_cells in checkpoint must be an int >= 16"),
    ("step_str", {"step": "three"}, "step in checkpoint must be an int"),
    ("optimizer_list", {"optimizer": [1, 2]}, "optimiser state in checkpoint is malformed"),
]


@pytest.mark.parametrize("name,changes,says", CRAFTED, ids=[c[0] for c in CRAFTED])
def test_K3_crafted_checkpoints_are_checkpoint_errors(tmp_path, tiny_model, name, changes, says):
    path = _craft(tmp_path, tiny_model, f"{name}.pt", **changes)
    with pytest.raises(CheckpointError, match=says) as info:
        load_checkpoint(path)
    assert str(info.value).startswith(f"{path}: ")


@pytest.mark.parametrize(
    "name,changes,says",
    [CRAFTED[0], CRAFTED[1], CRAFTED[4]],
    ids=["state_int", "width_1000", "crop_big"],
)
def test_K3_crafted_checkpoints_exit_2_at_eval(tmp_path, capsys, tiny_model, name, changes, says):
    from relfixtures import write_odometry

    write_odometry(tmp_path / "kitti")
    path = _craft(tmp_path, tiny_model, f"{name}.pt", **changes)
    argv = ["eval", "--seq", "09", "--data", str(tmp_path / "kitti"), "--checkpoint", str(path)]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    line = err[err.rfind("flowviz eval: ") :].splitlines()[0]
    assert line.startswith(f"flowviz eval: {path}: ") and re.search(says, line), line


def test_K3_crafted_checkpoint_is_422_in_the_app(tmp_path, tiny_model):
    """The app maps every FlowvizError, CheckpointError included, to a JSON 422."""
    from fastapi import FastAPI
    from fastapi.testclient import TestClient

    from app.errors import install_error_handlers
    from flowcore.pipeline import FlowPipeline

    path = _craft(tmp_path, tiny_model, "crop_big.pt", crop_cells="big")
    api = FastAPI()
    install_error_handlers(api)

    @api.get("/load")
    def load():
        FlowPipeline.from_checkpoint(path)

    r = TestClient(api).get("/load")
    assert r.status_code == 422, r.text
    assert "crop_cells in checkpoint" in r.text


# ------------------------------------------------------------------ resume


@pytest.fixture
def toy_source(monkeypatch):
    """Training pairs from an in-memory toy sequence instead of a twin (seconds, not a
    minute): the CLI builds its PairSource in flowcore.train.loop."""
    from flowcore.train import loop
    from flowcore.train.data import PairSource

    def source(data, grid, **kwargs):
        return PairSource(data, grid, sequences=[ToySequence(4)], **kwargs)

    monkeypatch.setattr(loop, "PairSource", source)


def _tiny_cfg(tmp_path: Path, lr: float, name: str = "cfg.yaml") -> Path:
    d = {**copy.deepcopy(BASE), "data": {"twin_sequences": [], "frames_per_sequence": 4}}
    d["schedule"]["lr"] = lr
    return _write(tmp_path, name, yaml.safe_dump(d).encode())


def _train(cfg: Path, out: Path, *extra: str) -> int:
    return main(["train", "--config", str(cfg), "--out", str(out), "--no-progress", *extra])


def test_R1_resume_with_another_config_is_refused_unless_forced(tmp_path, capsys, toy_source):
    out = tmp_path / "run"
    assert _train(_tiny_cfg(tmp_path, 3e-4), out, "--steps", "3", "--stop-after", "1") == 0
    saved = (out / "config.yaml").read_text()
    # a stale temp file from a write killed mid-way
    stale = out / ".checkpoint.pt.tmp-k1ll3d"
    stale.write_bytes(b"half a checkpoint")
    changed = _tiny_cfg(tmp_path, 0.9, "changed.yaml")
    capsys.readouterr()
    assert _train(changed, out, "--steps", "3", "--resume") == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"flowviz train: {out / 'config.yaml'}: --resume with a different"), line
    assert "schedule.lr: 0.0003 -> 0.9" in line and "--force" in line, line
    assert (out / "config.yaml").read_text() == saved  # config.yaml does not lie
    assert not (out / "resume_log.jsonl").exists()
    assert _train(changed, out, "--steps", "3", "--stop-after", "1", "--resume", "--force") == 0
    assert not stale.exists()
    records = [json.loads(x) for x in (out / "resume_log.jsonl").read_text().splitlines()]
    assert records == [
        {
            "event": "resume",
            "step": 1,
            "time_utc": records[0]["time_utc"],
            "forced": True,
            "config_changes": {"schedule.lr": [0.0003, 0.9]},
        }
    ]
    assert load_train_config(out / "config.yaml").schedule.lr == 0.9
    # the same config again: no change, one more record
    assert _train(changed, out, "--steps", "3", "--resume") == 0
    last = json.loads((out / "resume_log.jsonl").read_text().splitlines()[-1])
    assert last["step"] == 2 and last["config_changes"] == {} and last["forced"] is False
    assert load_checkpoint(out / "final.pt").extra["step"] == 3


def test_R2_checkpoint_without_optimiser_state_is_a_checkpoint_error(tmp_path, capsys, toy_source):
    out = tmp_path / "run"
    cfg = _tiny_cfg(tmp_path, 3e-4)
    assert _train(cfg, out, "--steps", "1") == 0
    (out / "checkpoint.pt").write_bytes((out / "final.pt").read_bytes())  # weights only
    capsys.readouterr()
    assert _train(cfg, out, "--steps", "2", "--resume") == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"flowviz train: {out / 'checkpoint.pt'}: cannot resume from it: no "), (
        line
    )
    assert "optimizer" in line


def test_R3_force_without_resume_is_refused(tmp_path, capsys, no_training):
    assert _train(_tiny_cfg(tmp_path, 3e-4), tmp_path / "run", "--force") == 2
    assert "--force goes with --resume" in _one_line(capsys.readouterr().err)


def test_R4_stale_temp_files_are_removed_and_others_kept(tmp_path):
    from flowcore.train.resume import remove_stale_temp_files

    names = [".checkpoint.pt.tmp-a1", ".final.pt.tmp-b2", ".step_000010.pt.tmp-c3"]
    names += [".config.yaml.tmp-d4", ".train_log.jsonl.tmp-e5"]
    for n in [*names, "notes.tmp-x", ".other.tmp-y", "checkpoint.pt"]:
        (tmp_path / n).write_bytes(b"x")
    removed = remove_stale_temp_files(tmp_path)
    assert sorted(p.name for p in removed) == sorted(names)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".other.tmp-y",
        "checkpoint.pt",
        "notes.tmp-x",
    ]


def test_R5_resume_check_fills_in_defaults_and_ignores_init_checkpoint(tmp_path):
    """A config.yaml written before a section existed (no ``distill:``) is the same
    config; the weights a run started from do not matter once it has a checkpoint."""
    from flowcore.config_io import to_dict
    from flowcore.errors import FlowvizError
    from flowcore.train.resume import check_resume_config

    old = copy.deepcopy(BASE)
    old["run"]["init_checkpoint"] = "/somewhere/start.pt"
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(old))
    new = to_dict(load_train_config(_write(tmp_path, "n.yaml", yaml.safe_dump(BASE).encode())))
    assert check_resume_config(tmp_path, new, force=False, load=load_train_config) == {}
    new["schedule"]["batch_size"] = 2
    with pytest.raises(FlowvizError, match=r"\(schedule.batch_size: 1 -> 2\); pass --force"):
        check_resume_config(tmp_path, new, force=False, load=load_train_config)
    changes = check_resume_config(tmp_path, new, force=True, load=load_train_config)
    assert changes == {"schedule.batch_size": [1, 2]}
