"""GET /api/legend/{name}.png: the flow colour wheel (rim = the fixed full-scale magnitude)."""

from __future__ import annotations

from functools import lru_cache

from fastapi import APIRouter, Response

from app.deps import LegendDep
from app.schemas import ErrorOut
from app.views import legend_png
from flowcore.viz import FLOW_FULL_SCALE_CELLS

router = APIRouter(tags=["views"])


@lru_cache(maxsize=4)
def _legend(name: str) -> bytes:
    return legend_png(name)


@router.get(
    "/api/legend/{name}.png",
    responses={200: {"content": {"image/png": {}}}, 404: {"model": ErrorOut}},
    response_class=Response,
)
def legend(name: LegendDep) -> Response:
    return Response(
        _legend(name),
        media_type="image/png",
        headers={
            "Cache-Control": "max-age=3600",
            "X-Flow-Full-Scale-Cells": str(FLOW_FULL_SCALE_CELLS),
        },
    )
