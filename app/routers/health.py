"""GET /api/health: liveness, the viewer's port, the model and the cache's fill."""

from __future__ import annotations

import dataclasses

from fastapi import APIRouter, Request

from app.schemas import CacheOut, HealthOut, ModelOut
from flowcore import __version__

router = APIRouter(tags=["health"])

# async: answered on the event loop itself, so it never queues for a worker thread behind
# long requests (it only reads counters under the state's short-held lock).


@router.get("/api/health", response_model=HealthOut)
async def health(request: Request) -> HealthOut:
    state = request.app.state.flowviz.state  # not StateDep: a sync dependency takes a worker thread
    return HealthOut(
        status="ok",
        version=__version__,
        viewer_port=getattr(request.app.state, "viewer_port", None),
        model=ModelOut(**dataclasses.asdict(state.model_info())),
        cache=CacheOut(**dataclasses.asdict(state.cache_stats())),
    )
