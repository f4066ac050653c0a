"""Running one finetune job: K optimiser steps on a copy of the served model.

The copy is finetuned by :func:`flowcore.train.finetune.finetune_pair` (which rolls back a
step that goes NaN or spikes) while the served model keeps answering requests; when the job
ends, the tuned copy is installed unless the model changed meanwhile (a Reset), in which
case the job is "discarded". The loaded checkpoint file is never touched.

:class:`Finetuner` is the service the routes and the viewer call; the job records live in
the state (:meth:`app.state.AppState.create_job`, :meth:`~app.state.AppState.update_job`).
"""

from __future__ import annotations

import logging
import threading
import time

from app.jobs import FinetuneJob, FinetuneSettings
from app.state import AppState, NoPair
from flowcore.train.finetune import finetune_pair

log = logging.getLogger("flowviz.app")


class Finetuner:
    """Starts finetune jobs on the state's model, one thread per job."""

    def __init__(self, state: AppState):
        self._state = state

    def start(
        self,
        *,
        seq: str | None = None,
        frame: int | None = None,
        settings: FinetuneSettings | None = None,
    ) -> FinetuneJob:
        """Queue K finetune steps on the pair ending at ``frame`` (default: the current one);
        NoPair for frame 0, JobConflict while a job runs."""
        state = self._state
        cur = state.current
        seq = cur.seq if seq is None else seq
        frame = cur.frame if frame is None else frame
        state.check_frame(seq, frame)
        if frame == 0:
            raise NoPair(f"frame 0 of sequence {seq!r} has no previous frame to finetune on")
        job = state.create_job(seq, frame, settings)
        threading.Thread(
            target=run_finetune_job, args=(state, job.id), name=f"finetune-{job.id}", daemon=True
        ).start()
        return job


def run_finetune_job(state: AppState, job_id: str) -> None:
    job = state.job(job_id)
    assert job is not None
    try:
        model, version = state.model_copy()
        pipeline = state.pipeline()
        frame_1 = state.frame(job.seq, job.frame - 1)
        frame_2 = state.frame(job.seq, job.frame)
        state.update_job(job_id, state="running", model_version_before=version)
        curve: list[dict[str, float]] = []

        def on_step(step: int, terms: dict[str, float]) -> None:
            curve.append({"step": float(step), **terms})
            state.update_job(job_id, steps_done=step, terms_after=dict(terms), curve=list(curve))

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
            finished_s=time.time(),
        )
    except Exception as exc:
        log.exception("finetune job %s failed", job_id)
        state.update_job(
            job_id, state="failed", error=f"{type(exc).__name__}: {exc}", finished_s=time.time()
        )
