"""GET /api/model, POST /api/model/reset (the loaded weights), POST /api/model/save (Save as)."""

from __future__ import annotations

import dataclasses

from fastapi import APIRouter

from app.deps import StateDep
from app.schemas import ErrorOut, ModelOut, SaveOut, SaveRequest

router = APIRouter(tags=["model"])


@router.get("/api/model", response_model=ModelOut)
def model_info(state: StateDep) -> ModelOut:
    return ModelOut(**dataclasses.asdict(state.model_info()))


@router.post("/api/model/reset", response_model=ModelOut)
def reset(state: StateDep) -> ModelOut:
    state.reset_model()
    return ModelOut(**dataclasses.asdict(state.model_info()))


@router.post(
    "/api/model/save",
    response_model=SaveOut,
    status_code=201,
    responses={
        409: {"model": ErrorOut, "description": "exists, or is the loaded checkpoint"},
        422: {
            "model": ErrorOut,
            "description": "no name, not a safe file name, outside the save folder, not a "
            "checkpoint suffix, no such folder, not writable",
        },
        507: {"model": ErrorOut, "description": "disk full, or the save quota is reached"},
    },
)
def save_as(body: SaveRequest, state: StateDep) -> SaveOut:
    path = state.save_model_as(body.path)
    return SaveOut(path=str(path), model_version=state.model_version)
