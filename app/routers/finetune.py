"""POST /api/finetune (a job id back), GET /api/jobs/{id}, and the finetune settings."""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path

from app.deps import FinetuneDep, StateDep
from app.present import job_out
from app.schemas import ErrorOut, FinetuneRequest, FinetuneSettingsBody, FinetuneSettingsOut, JobOut

router = APIRouter(tags=["finetune"])

# Any short id is looked up (an unknown one, "nope" included, is 404 as the docs say);
# only an over-long one is a malformed request (422).
JobId = Annotated[str, Path(min_length=1, max_length=24)]


@router.post(
    "/api/finetune",
    response_model=JobOut,
    status_code=202,
    responses={404: {"model": ErrorOut}, 409: {"model": ErrorOut}, 422: {"model": ErrorOut}},
)
def start_finetune(body: FinetuneRequest, state: StateDep, finetuner: FinetuneDep) -> JobOut:
    if body.seq is not None:
        state.catalogue.entry(body.seq)
    overrides = {
        k: v
        for k, v in body.model_dump(include={"steps", "lr", "sigma_cells"}).items()
        if v is not None
    }
    try:
        settings = replace(state.finetune_settings, **overrides)
    except ValueError as exc:
        raise HTTPException(422, str(exc)) from None
    job = finetuner.start(seq=body.seq, frame=body.frame, settings=settings)
    return job_out(job)


@router.get("/api/jobs", response_model=list[JobOut])
def list_jobs(state: StateDep) -> list[JobOut]:
    with state.lock:
        ids = [j.id for j in state.jobs.all()]
    return [job_out(j) for j in (state.job(i) for i in ids) if j is not None]


@router.get("/api/jobs/{job_id}", response_model=JobOut, responses={404: {"model": ErrorOut}})
def get_job(job_id: JobId, state: StateDep) -> JobOut:
    job = state.job(job_id)
    if job is None:
        raise HTTPException(404, f"no finetune job {job_id!r}")
    return job_out(job)


@router.get("/api/finetune/settings", response_model=FinetuneSettingsOut)
def get_settings(state: StateDep) -> FinetuneSettingsOut:
    s = state.finetune_settings
    return FinetuneSettingsOut(steps=s.steps, lr=s.lr, sigma_cells=s.sigma_cells)


@router.put(
    "/api/finetune/settings",
    response_model=FinetuneSettingsOut,
    responses={422: {"model": ErrorOut}},
)
def put_settings(body: FinetuneSettingsBody, state: StateDep) -> FinetuneSettingsOut:
    try:
        s = state.set_finetune_settings(
            **{k: v for k, v in body.model_dump().items() if v is not None}
        )
    except ValueError as exc:
        raise HTTPException(422, str(exc)) from None
    return FinetuneSettingsOut(steps=s.steps, lr=s.lr, sigma_cells=s.sigma_cells)
