"""Per-frame resources: view PNGs, the pair result, the boxes (frame i = pair (i-1, i))."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from app.deps import FrameDep, StateDep, ViewDep
from app.present import box_drops, boxes_out, result_out
from app.schemas import BoxesOut, ErrorOut, ResultOut
from app.views import render_layer
from flowcore.conventions import invert_se3
from flowcore.grid.layers import LAYER_NAMES
from flowcore.viz import encode_png

router = APIRouter(tags=["frames"])

ERRORS = {
    404: {"model": ErrorOut},
    409: {"model": ErrorOut, "description": "frame 0 has no pair (its grid-layer views exist)"},
}


@router.get(
    "/api/sequences/{seq}/frames/{i}/views/{view}.png",
    responses={200: {"content": {"image/png": {}}}, **ERRORS},
    response_class=Response,
)
def view_png(frame: FrameDep, view: ViewDep, state: StateDep, request: Request) -> Response:
    if frame.index == 0 and view in LAYER_NAMES:
        # a grid layer needs one frame, so frame 0 (no pair) has its layer views too
        grid = state.pipeline().grids(state.sequence(frame.seq).frame(0))
        return Response(encode_png(render_layer(grid, view)), media_type="image/png")
    entry = state.pair(frame.seq, frame.index)
    etag = f'"{frame.seq}-{frame.index}-{entry.key.weights[:16]}-{hash(entry.key.analysis) & 0xFFFFFFFF:x}-{view}"'
    headers = {"ETag": etag, "Cache-Control": "no-cache"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    png = state.view_png(frame.seq, frame.index, view)
    return Response(png, media_type="image/png", headers=headers)


@router.get("/api/sequences/{seq}/frames/{i}/result", response_model=ResultOut, responses=ERRORS)
def frame_result(frame: FrameDep, state: StateDep) -> ResultOut:
    entry = state.pair(frame.seq, frame.index)
    poses, note = state.reference_poses(frame.seq)
    ref = None if poses is None else invert_se3(poses[frame.index]) @ poses[frame.index - 1]
    return result_out(
        frame.seq,
        entry.result,
        model_version=state.model_version,
        reference_T=ref,
        reference_note=note,
        loss_config=entry.loss_config,
    )


@router.get("/api/sequences/{seq}/frames/{i}/boxes", response_model=BoxesOut, responses=ERRORS)
def frame_boxes(frame: FrameDep, state: StateDep) -> BoxesOut:
    r = state.pair(frame.seq, frame.index).result
    dropped, notes = box_drops(r)
    return BoxesOut(
        seq=frame.seq,
        frame=frame.index,
        last=boxes_out(r.boxes_last),
        current=boxes_out(r.boxes_current),
        propagated=boxes_out(r.boxes_propagated),
        dropped=dropped,
        notes=notes,
    )
