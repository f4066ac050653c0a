"""Recursive moving-object extraction (DESIGN.md ``flowviz extract``; flowcore.extract).

``POST /api/extract`` runs the extraction on the pair (i-1, i) of the requested frame
(default: the current sequence and frame) with the flow of the cached pair result: the
served network's (``model``), the twin's ground truth (``gt``) or DIS on the result's grid
maps (``dis``). ``GET /api/sequences/{seq}/frames/{i}/extract/mask.png`` is the levels
coloured on frame i-1's grid (level 0 grey, each moving level its own colour, as
``colour`` in the response says).

Both, and the viewer's extraction panel, go through :func:`extraction_views`, memoised on
the cached pair (as the view PNGs are) by flow source and depth, so they follow the model
version and the pair's cache life; the computation runs under the entry's own lock, never
the state's.

``modality: camera`` runs the camera pipeline's recursive extraction on the optical flow
of the pair's images (:mod:`app.camera_extract`; flow ``model``, the server's camera
network, ``dis`` or ``gt`` on the twin; the default is ``model`` when the server has a
camera network, else ``dis``; ``model`` without one is a 422). The response has the
grid's top-level keys (``cells`` null), camera levels (unit t, pixels, epipolar residuals)
and an ``image`` record; ``mask.png?modality=camera`` is the levels on frame i-1's image
pixels.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Response

from app.camera import NO_CAMERA_NETWORK, CameraStore
from app.camera_extract import camera_extraction
from app.deps import CameraDep, FrameDep, StateDep
from app.results import CachedPair
from app.schemas import (
    EXTRACT_MAX_DEPTH,
    CameraExtractOut,
    ErrorOut,
    ExtractCells,
    ExtractFlow,
    ExtractOut,
    ExtractRequest,
)
from app.state import AppState
from flowcore.bench.extract import MIN_GT_CELLS, level_scores
from flowcore.extract import extract_motions, levels_to_rgb
from flowcore.extract.evaluate import score_pair
from flowcore.extract.flows import flow_from_result
from flowcore.extract.render import level_map_in_frame_2
from flowcore.extract.report import extraction_record
from flowcore.grid.gt import rasterise_gt
from flowcore.viz import encode_png

router = APIRouter(tags=["extract"])

ERRORS = {
    404: {"model": ErrorOut, "description": "unknown sequence or frame; camera: no images"},
    409: {"model": ErrorOut, "description": "frame 0 has no pair"},
    503: {"model": ErrorOut, "description": "the long-work queue is full (app.work)"},
    422: {
        "model": ErrorOut,
        "description": "bad body; gt flow off the twin; camera with model flow and no camera "
        "network; no motion fits",
    },
}
Modality = Literal["grid", "camera"]


@dataclass(frozen=True)
class ExtractionViews:
    """What the router and the viewer show of one extraction (memoised on the pair).

    record: :func:`extraction_record` (JSON-ready); png: the levels on frame 1's grid;
    level_map_2: (H, W) int16 levels moved into frame 2's grid (the viewer's scan).
    """

    record: dict
    png: bytes
    level_map_2: np.ndarray
    entry: CachedPair


def _compute(state: AppState, entry: CachedPair, seq: str, frame: int, flow, cells, depth):
    r = entry.result
    f1, f2 = state.frame(seq, frame - 1), state.frame(seq, frame)
    pf = flow_from_result(flow, r, f1, f2, cells=cells)
    ex = extract_motions(pf.flow_cells, pf.weights, r.spec, depth=depth)
    scores = score_pair(ex, f1, f2, r.spec) if f1.gt is not None else None
    record = extraction_record(ex, scores, r.spec)
    if f1.gt is not None:
        gt = rasterise_gt(f1, f2, r.spec)
        record["gt_scores"] = level_scores(
            ex, gt.instance_id, gt.moving_mask <= 0.5, gt.valid > 0, min_gt=MIN_GT_CELLS
        )
    return record, encode_png(levels_to_rgb(ex)), level_map_in_frame_2(ex, r.spec)


def extraction_views(
    state: AppState, seq: str, frame: int, *, flow: str, depth: int, cells: str = "occupied"
) -> ExtractionViews:
    """The extraction of the pair (frame-1, frame), computed once per cached pair result,
    flow source, cell selection and depth. Raises like :meth:`AppState.pair` (NoPair, FrameOutOfRange)
    and FlowvizError (gt flow off the twin, no occupied cell)."""
    entry = state.pair(seq, frame)
    name = f"extract:{flow}:{cells}:{depth}"
    made: dict = {}

    def compute():
        if not made:
            made["v"] = _compute(state, entry, seq, frame, flow, cells, depth)
        return made["v"]

    raw = state.rendered(entry, f"{name}:json", lambda: json.dumps(compute()[0]).encode())
    png = state.rendered(entry, f"{name}:png", lambda: compute()[1])
    level_map_2 = state.rendered(entry, f"{name}:map2", lambda: compute()[2])
    return ExtractionViews(json.loads(raw), png, level_map_2, entry)


def mask_url(seq: str, frame: int, flow: str, cells: str | None, depth: int) -> str:
    """The levels PNG of an extraction; ``cells`` None: the camera modality."""
    base = f"/api/sequences/{seq}/frames/{frame}/extract/mask.png?depth={depth}&flow={flow}"
    return f"{base}&modality=camera" if cells is None else f"{base}&cells={cells}"


def _camera_flow(camera: CameraStore, flow: str | None) -> str:
    """The camera flow asked for, or the default (model with a camera network, else dis);
    model without a camera network is a 422."""
    if flow == "model" and not camera.has_network:
        raise HTTPException(422, f"modality 'camera' with {NO_CAMERA_NETWORK}")
    return flow or camera.default_flow


@router.post(
    "/api/extract",
    response_model=ExtractOut | CameraExtractOut,
    responses=ERRORS,
    description="Recursive rigid-motion extraction of the pair (i-1, i): grid (scene flow "
    "of the grid maps) or camera (optical flow of image_2, five-point levels).",
)
def extract(
    body: ExtractRequest, state: StateDep, camera: CameraDep
) -> ExtractOut | CameraExtractOut:
    cur = state.current
    seq = body.seq or cur.seq
    state.catalogue.entry(seq)  # unknown sequence: 404
    frame = body.frame
    if frame is None:
        if seq != cur.seq:
            raise HTTPException(422, f"frame is required for a sequence ({seq!r}) not shown now")
        frame = cur.frame
    state.check_frame(seq, frame)  # out of range: 404
    common = {"seq": seq, "frame": frame, "pair": (frame - 1, frame), "depth": body.depth}
    if body.modality == "camera":
        flow = _camera_flow(camera, body.flow)
        views = state.work.run(
            "extract",
            seq,
            lambda: camera_extraction(camera, seq, frame, flow=flow, depth=body.depth),
        )
        return CameraExtractOut(
            **common,
            modality="camera",
            flow=flow,
            model_version=state.model_version,
            mask_url=mask_url(seq, frame, flow, None, body.depth),
            **views.record,
        )
    flow = body.flow or "model"
    views = state.work.run(
        "extract",
        seq,
        lambda: extraction_views(state, seq, frame, flow=flow, depth=body.depth, cells=body.cells),
    )
    return ExtractOut(
        **common,
        modality="grid",
        flow=flow,
        cells=body.cells,
        model_version=state.model_version,
        mask_url=mask_url(seq, frame, flow, body.cells, body.depth),
        **views.record,
    )


@router.get(
    "/api/sequences/{seq}/frames/{i}/extract/mask.png",
    responses={200: {"content": {"image/png": {}}}, **ERRORS},
    response_class=Response,
)
def extract_mask_png(
    frame: FrameDep,
    state: StateDep,
    camera: CameraDep,
    depth: Annotated[int, Query(ge=1, le=EXTRACT_MAX_DEPTH)] = 2,
    flow: Annotated[
        ExtractFlow | None,
        Query(description="default: model (grid); camera: model with a camera network, else dis"),
    ] = None,
    cells: Annotated[ExtractCells, Query()] = "occupied",
    modality: Annotated[Modality, Query()] = "grid",
) -> Response:
    if modality == "camera":
        f = _camera_flow(camera, flow)
        png = state.work.run(
            "extract",
            frame.seq,
            lambda: camera_extraction(camera, frame.seq, frame.index, flow=f, depth=depth).png,
        )
    else:
        f = flow or "model"
        png = state.work.run(
            "extract",
            frame.seq,
            lambda: (
                extraction_views(
                    state, frame.seq, frame.index, flow=f, depth=depth, cells=cells
                ).png
            ),
        )
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})
