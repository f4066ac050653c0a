"""The views' legends: ``GET /api/legend`` (what every view's colours mean, the grid's
geometry for the scale bar and orientation marks, the viewer's point colours) and
``GET /api/legend/{name}.png`` (the flow colour wheel, rim = the fixed full-scale
magnitude, and the colour bars of :func:`app.views.view_info`)."""

from __future__ import annotations

from functools import lru_cache

from fastapi import APIRouter, Response

from app.camera import CAMERA_FLOW_FULL_SCALE_PX
from app.deps import LegendDep, StateDep
from app.schemas import ErrorOut, LegendOut
from app.views import legend_png, view_info, viewer_point_legend
from flowcore.viz import FLOW_FULL_SCALE_CELLS

router = APIRouter(tags=["views"])


@lru_cache(maxsize=16)
def _legend(name: str) -> bytes:
    return legend_png(name)


@router.get("/api/legend", response_model=LegendOut)
def legends(state: StateDep) -> LegendOut:
    spec = state.pipeline().spec
    return LegendOut(
        grid={
            "extent_m": spec.extent_m,
            "cell_m": spec.cell_m,
            "cells": spec.size,
            "up": "forward (+x of frame i's lidar)",
            "left": "left (+y)",
            "centre": "the sensor",
        },
        flow_full_scale_cells=FLOW_FULL_SCALE_CELLS,
        flow_full_scale_m_per_frame=FLOW_FULL_SCALE_CELLS * spec.cell_m,
        camera_flow_full_scale_px=CAMERA_FLOW_FULL_SCALE_PX,
        views=view_info(spec, state.loss_config),
        viewer_points=viewer_point_legend(),
    )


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
