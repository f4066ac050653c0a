"""GET /api/sequences/{seq}/trajectory: estimated (chained pair motions) and reference."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.deps import SeqDep, StateDep
from app.present import track_out
from app.schemas import ErrorOut, TrajectoryOut

router = APIRouter(tags=["trajectory"])


@router.get(
    "/api/sequences/{seq}/trajectory",
    response_model=TrajectoryOut,
    responses={404: {"model": ErrorOut}},
)
def trajectory(
    seq: SeqDep,
    state: StateDep,
    compute_to: Annotated[
        int | None,
        Query(
            ge=0,
            le=10_000_000,
            description="compute missing pairs up to this frame (a few per request)",
        ),
    ] = None,
) -> TrajectoryOut:
    t = state.trajectory(seq, compute_to=compute_to)
    return TrajectoryOut(
        seq=t.seq,
        frames=t.n_frames,
        frame="lidar_0",
        estimated=track_out(t.estimated),
        reference=None if t.reference is None else track_out(t.reference),
        reference_note=t.reference_note,
        computed_now=t.computed_now,
        complete=t.complete,
    )
