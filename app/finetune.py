"""Running one finetune job: K optimiser steps on a copy of the served model.

The copy is finetuned by :func:`flowcore.train.finetune.finetune_pair` (which rolls back a
step that goes NaN or spikes) while the served model keeps answering requests; when the job
ends, the tuned copy is installed unless the model changed meanwhile (a Reset), in which
case the job is "discarded". The loaded checkpoint file is never touched.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from flowcore.train.finetune import finetune_pair

if TYPE_CHECKING:
    from app.state import AppState

log = logging.getLogger("flowviz.app")


def run_finetune_job(state: AppState, job_id: str) -> None:
    job = state.job(job_id)
    assert job is not None
    try:
        state.update_job(job_id, state="running", phase="copying the model, gridding the pair")
        model, version = state.model_copy()
        pipeline = state.pipeline()
        frame_1 = state.frame(job.seq, job.frame - 1)
        frame_2 = state.frame(job.seq, job.frame)
        state.update_job(job_id, model_version_before=version)
        curve: list[dict[str, float]] = []
        # share of a step each phase starts at (the loss before counts into step 1)
        starts = {"loss before": 0.1, "forward + backward": 0.3, "loss after": 0.75}

        def on_phase(step: int, name: str) -> None:
            label = name if step == 0 else f"step {step}/{job.settings.steps}: {name}"
            state.update_job(job_id, phase=label, step_fraction=starts.get(name, 0.0))

        def on_step(step: int, terms: dict[str, float]) -> None:
            curve.append({"step": float(step), **terms})
            state.update_job(
                job_id,
                steps_done=step,
                step_fraction=0.0,
                terms_after=dict(terms),
                curve=list(curve),
            )

        s = job.settings
        report = finetune_pair(
            model,
            frame_1,
            frame_2,
            pipeline=pipeline,
            loss_config=pipeline.loss_config,
            steps=s.steps,
            lr=s.lr,
            sigma_cells=s.sigma_cells,
            on_step=on_step,
            on_phase=on_phase,
        )
        installed = (
            state.install_model(model, based_on_version=version)
            if report.steps_done > 0
            else version
        )
        state.update_job(
            job_id,
            state="discarded" if installed is None else "done",
            steps_done=report.steps_done,
            terms_before=dict(report.terms_before),
            terms_after=dict(report.terms_after),
            curve=[
                {"step": float(c["step"]), **{k: float(v) for k, v in c.items() if k != "step"}}
                for c in report.curve
            ],
            rolled_back=report.rolled_back,
            reason=report.reason
            if installed is not None
            else "the model was reset or replaced while this job ran; its result was dropped",
            model_version_after=installed,
            phase=None,
            step_fraction=0.0,
            finished_s=time.time(),
        )
    except Exception as exc:
        log.exception("finetune job %s failed", job_id)
        state.update_job(
            job_id,
            state="failed",
            error=f"{type(exc).__name__}: {exc}",
            phase=None,
            finished_s=time.time(),
        )
