"""GET|PUT /api/current: the frame both UIs show; GET with ``after`` long-polls for a change."""

from __future__ import annotations

import asyncio
import time
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query

from app.deps import StateDep
from app.schemas import CurrentOut, CurrentUpdate, ErrorOut
from app.state import AppState

router = APIRouter(tags=["current"])
POLL_S = 0.05


def current_out(state: AppState) -> CurrentOut:
    cur = state.current
    return CurrentOut(
        seq=cur.seq,
        frame=cur.frame,
        playing=cur.playing,
        fps=cur.fps,
        version=cur.version,
        frames=len(state.sequence(cur.seq)),
    )


@router.get("/api/current", response_model=CurrentOut)
async def get_current(
    state: StateDep,
    after: Annotated[
        int | None, Query(ge=0, le=2**62, description="wait until version > after")
    ] = None,
    timeout: Annotated[float, Query(ge=0.0, le=30.0, allow_inf_nan=False)] = 20.0,
) -> CurrentOut:
    # Polls a lock-free snapshot on the event loop: a waiting client holds no worker thread.
    if after is not None:
        deadline = time.monotonic() + min(timeout, state.config.long_poll_max_s)
        while state.current.version <= after and time.monotonic() < deadline and not state.closed:
            await asyncio.sleep(POLL_S)
    return current_out(state)


@router.put(
    "/api/current",
    response_model=CurrentOut,
    responses={404: {"model": ErrorOut}, 422: {"model": ErrorOut}},
)
def put_current(body: CurrentUpdate, state: StateDep) -> CurrentOut:
    if body.seq is not None:
        state.catalogue.entry(body.seq)  # 404 for an unknown id
    try:
        state.set_current(seq=body.seq, frame=body.frame, playing=body.playing, fps=body.fps)
    except ValueError as exc:
        raise HTTPException(422, str(exc)) from None
    if body.step:
        state.step(body.step)
    return current_out(state)
