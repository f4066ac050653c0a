"""Finetune jobs: K steps on a copy of the model, installed when done, the file never touched."""

from __future__ import annotations

import dataclasses
import hashlib
import time

import pytest
from appfixtures import SMALL_SPEC, StreetSequence, small_pipeline

from app.bootstrap import build_services
from app.config import ServeConfig
from app.jobs import FinetuneSettings, JobConflict
from app.model_store import ModelOrigin
from app.state import NoPair
from flowcore.pipeline import FlowPipeline
from flowcore.train.checkpoint import save_checkpoint


def wait_job(state, job_id, timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = state.job(job_id)
        if job.finished:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish")


@pytest.fixture
def ckpt_state(tmp_path):
    p = small_pipeline()
    path = save_checkpoint(tmp_path / "loaded.pt", p.model, p.model_config)
    pipeline = FlowPipeline.from_checkpoint(path, spec=SMALL_SPEC)
    s = build_services(
        ServeConfig(seq="09", checkpoint=path, save_dir=tmp_path),
        pipeline=pipeline,
        origin=ModelOrigin(path, untrained=False),
        opener=lambda seq, root: StreetSequence(name=seq),
    )
    yield s, path
    s.close()


def test_a_finetune_job_reports_terms_and_installs_new_weights(ckpt_state):
    services, path = ckpt_state
    state, finetuner = services.state, services.finetune
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    flow_before = state.pair("09", 2).result.flow_fw.copy()
    job = finetuner.start(frame=2, settings=FinetuneSettings(steps=3, lr=1e-3))
    job = wait_job(state, job.id)
    assert job.state == "done", job.error
    assert job.steps_done == 3 and len(job.curve) == 3 and job.progress == 1.0
    assert set(job.terms_before) >= {"total", "data"} and set(job.terms_after) == set(
        job.terms_before
    )
    assert job.terms_after["total"] != pytest.approx(job.terms_before["total"])
    assert state.model_version == job.model_version_after == 1
    assert state.model_info().finetuned
    assert (state.pair("09", 2).result.flow_fw != flow_before).any()
    state.reset_model()
    assert (state.pair("09", 2).result.flow_fw == flow_before).all()
    out = state.save_model_as(str(path.with_name("tuned.pt")))
    assert out.is_file()
    assert hashlib.sha256(path.read_bytes()).hexdigest() == sha  # the loaded file: never written


def test_a_second_job_while_one_runs_is_refused(ckpt_state):
    services, _ = ckpt_state
    state, finetuner = services.state, services.finetune
    job = finetuner.start(frame=1, settings=FinetuneSettings(steps=20, lr=1e-5))
    try:
        with pytest.raises(JobConflict):
            finetuner.start(frame=1)
    finally:
        wait_job(state, job.id)


def test_finetune_needs_a_pair(ckpt_state):
    services, _ = ckpt_state
    finetuner = services.finetune
    with pytest.raises(NoPair):
        finetuner.start(frame=0)


def test_a_reset_during_a_job_discards_its_result(ckpt_state, monkeypatch):
    services, _ = ckpt_state
    state, finetuner = services.state, services.finetune
    import app.finetune as ft

    original = ft.finetune_pair

    def slow(*args, **kwargs):
        report = original(*args, **kwargs)
        state.reset_model()  # the user pressed Reset while the job ran
        return report

    monkeypatch.setattr(ft, "finetune_pair", slow)
    job = wait_job(state, finetuner.start(frame=1, settings=FinetuneSettings(steps=1)).id)
    assert job.state == "discarded" and "reset" in job.reason
    assert not state.model_info().finetuned


def test_a_step_that_goes_nan_is_rolled_back_and_reported(ckpt_state, monkeypatch):
    services, _ = ckpt_state
    state, finetuner = services.state, services.finetune
    import torch

    import flowcore.train.finetune as core

    original = core.compute_losses
    calls = {"n": 0}

    def poisoned(*args, **kwargs):
        out = original(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] >= 3:  # before, step 1 loss, then the check after step 1 goes NaN
            out = dataclasses.replace(out, total=out.total * torch.tensor(float("nan")))
        return out

    monkeypatch.setattr(core, "compute_losses", poisoned)
    flow_before = state.pair("09", 1).result.flow_fw.copy()
    job = wait_job(state, finetuner.start(frame=1, settings=FinetuneSettings(steps=3)).id)
    assert job.rolled_back and "rolled back" in job.reason
    assert job.steps_done == 0 and state.model_version == 0
    assert (state.pair("09", 1).result.flow_fw == flow_before).all()
