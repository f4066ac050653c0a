"""GET /api/sequences/{seq}/trajectory: estimated (chained pair motions) and reference;
GET /api/work, GET|DELETE /api/work/{id}: the long jobs (app.work).

``compute_to=N`` no longer computes in the request: it queues (or joins, and keeps alive)
the one trajectory job of this sequence, model version and weights, and answers at once
(or after up to ``wait`` seconds) with the trajectory known so far and the job: keep
asking to follow it; a job nobody asks about for 20 s stops. ``computed_now`` is the
number of pairs the job has computed so far.
"""

from __future__ import annotations

import asyncio
import time
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query
from starlette.concurrency import run_in_threadpool

from app.deps import SeqDep, StateDep
from app.present import track_out
from app.schemas import ErrorOut, TrajectoryOut, WorkOut
from app.work import WorkJob

router = APIRouter(tags=["trajectory"])

MAX_WAIT_S = 30.0
WorkId = Annotated[str, Path(min_length=1, max_length=24, pattern=r"^(tr|ex)-[0-9]{1,12}$")]


def work_out(job: WorkJob) -> WorkOut:
    return WorkOut(
        id=job.id,
        kind=job.kind,
        seq=job.seq,
        state=job.state,
        progress=job.progress,
        done=job.done,
        total=job.total,
        target=job.target,
        reason=job.reason,
        error=job.error,
    )


@router.get(
    "/api/sequences/{seq}/trajectory",
    response_model=TrajectoryOut,
    responses={404: {"model": ErrorOut}, 503: {"model": ErrorOut}},
)
async def trajectory(
    seq: SeqDep,
    state: StateDep,
    compute_to: Annotated[
        int | None,
        Query(
            ge=0,
            le=10_000_000,
            description="queue a job computing the missing pairs up to this frame",
        ),
    ] = None,
    wait: Annotated[
        float,
        Query(ge=0.0, le=MAX_WAIT_S, description="seconds to wait for the job to finish"),
    ] = 0.0,
) -> TrajectoryOut:
    job = None
    if compute_to is not None:
        job = await run_in_threadpool(state.trajectory_job, seq, compute_to)
        deadline = time.monotonic() + wait
        while job is not None and not job.finished and time.monotonic() < deadline:
            await asyncio.sleep(min(0.1, max(deadline - time.monotonic(), 0.0)))
            job = state.work.get(job.id)
    t = await run_in_threadpool(state.trajectory, seq)
    return TrajectoryOut(
        seq=t.seq,
        frames=t.n_frames,
        frame="lidar_0",
        estimated=track_out(t.estimated),
        reference=None if t.reference is None else track_out(t.reference),
        reference_note=t.reference_note,
        computed_now=0 if job is None else job.done,
        complete=t.complete,
        job=None if job is None else work_out(job),
        kiss_icp=None if t.kiss_icp is None else track_out(t.kiss_icp),
        kiss_icp_note=t.kiss_icp_note,
    )


@router.get("/api/work", response_model=list[WorkOut])
def list_work(state: StateDep) -> list[WorkOut]:
    return [work_out(j) for j in state.work.all()]


@router.get("/api/work/{job_id}", response_model=WorkOut, responses={404: {"model": ErrorOut}})
def get_work(job_id: WorkId, state: StateDep) -> WorkOut:
    job = state.work.get(job_id)
    if job is None:
        raise HTTPException(404, f"no long job {job_id!r}")
    return work_out(job)


@router.delete("/api/work/{job_id}", response_model=WorkOut, responses={404: {"model": ErrorOut}})
def cancel_work(job_id: WorkId, state: StateDep) -> WorkOut:
    return work_out(state.work.cancel(job_id))
