"""GET /api/changes: the one change feed every client follows (a long-poll).

Each answer is the whole shared state (frame and sequence, loss weights, finetune
settings, model version, the newest finetune job, the long jobs) with the kinds changed
since ``?after=CURSOR``; with ``after`` it waits (up to ``timeout`` s) for the next change.
The wait reads a lock-free cursor on the event loop, so a waiting client holds no worker
thread; when the server shuts down every open poll answers at once with ``closing: true``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from typing import Annotated

from fastapi import APIRouter, Query

from app.deps import StateDep
from app.present import job_out
from app.routers.current import current_out
from app.routers.trajectory import work_out
from app.schemas import ChangesOut, FinetuneSettingsOut, LossWeightsOut, ModelOut
from app.state import AppState

router = APIRouter(tags=["current"])
POLL_S = 0.05


def changes_out(state: AppState, after: int | None) -> ChangesOut:
    changes = state.changes_since(after)
    with state.lock:
        latest = state.jobs.latest()
    job = None if latest is None else state.job(latest.id)
    jobs = state.work.all()
    work = [j for j in jobs if not j.finished] + [j for j in jobs[-1:] if j.finished]
    s = state.finetune_settings
    return ChangesOut(
        cursor=changes.cursor,
        changed=list(changes.kinds),
        revisions=changes.revisions,
        closing=state.closed,
        current=current_out(state),
        loss_weights=LossWeightsOut(**state.loss_weights()),
        finetune_settings=FinetuneSettingsOut(steps=s.steps, lr=s.lr, sigma_cells=s.sigma_cells),
        model=ModelOut(**dataclasses.asdict(state.model_info())),
        job=None if job is None else job_out(job),
        work=[work_out(j) for j in work],
    )


@router.get("/api/changes", response_model=ChangesOut)
async def get_changes(
    state: StateDep,
    after: Annotated[
        int | None, Query(ge=0, le=2**62, description="wait until a change after this cursor")
    ] = None,
    timeout: Annotated[float, Query(ge=0.0, le=30.0, allow_inf_nan=False)] = 20.0,
) -> ChangesOut:
    if after is not None:
        deadline = time.monotonic() + min(timeout, state.config.long_poll_max_s)
        while state.cursor == after and time.monotonic() < deadline and not state.closed:
            await asyncio.sleep(POLL_S)
    return changes_out(state, after)
