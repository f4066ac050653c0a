"""GET /api/health: liveness, the viewer's port, the model and the cache's fill."""

from __future__ import annotations

import dataclasses

from fastapi import APIRouter, Request

from app.deps import StateDep
from app.schemas import CacheOut, HealthOut, ModelOut
from flowcore import __version__

router = APIRouter(tags=["health"])


@router.get("/api/health", response_model=HealthOut)
def health(state: StateDep, request: Request) -> HealthOut:
    return HealthOut(
        status="ok",
        version=__version__,
        viewer_port=getattr(request.app.state, "viewer_port", None),
        model=ModelOut(**dataclasses.asdict(state.model_info())),
        cache=CacheOut(**dataclasses.asdict(state.cache_stats())),
    )
