"""GET|PUT /api/loss-weights: the loss weights (LossConfig's ``w_*`` fields), the sliders."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from app.deps import StateDep
from app.schemas import ErrorOut, LossWeightsOut, LossWeightsUpdate

router = APIRouter(tags=["loss weights"])


@router.get("/api/loss-weights", response_model=LossWeightsOut)
def get_loss_weights(state: StateDep):
    return LossWeightsOut(**state.loss_weights())


@router.put(
    "/api/loss-weights", response_model=LossWeightsOut, responses={422: {"model": ErrorOut}}
)
def put_loss_weights(body: LossWeightsUpdate, state: StateDep):  # type: ignore[valid-type]
    updates = {k: v for k, v in body.model_dump().items() if v is not None}
    try:
        return LossWeightsOut(**state.set_loss_weights(updates))
    except ValueError as exc:
        raise HTTPException(422, str(exc)) from None
