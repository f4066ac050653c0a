"""Camera views of a frame: ``GET /api/sequences/{seq}/frames/{i}/camera/{view}.png``.

Views (:mod:`app.camera`): ``image`` (frame i's left colour image), ``optical_flow`` (the
pair's flow, HSV with one fixed scale), ``reference_mask`` (the 8-point reference mask,
white = 1) and ``motion_mask`` (the camera pipeline's static mask: weighted pixels with
reference mask >= 0.5, white = static). Frame i is the pair (i-1, i): frame 0 has none
(409). ``?flow=dis`` (default, OpenCV DIS) or ``?flow=gt`` (the twin's ground truth; 422
elsewhere). A sequence without camera images or an unknown view is a 404.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from app.camera import CameraFlow
from app.deps import CameraViewDep, FrameDep, StateDep
from app.schemas import ErrorOut

router = APIRouter(tags=["camera"])

ERRORS = {
    404: {"model": ErrorOut, "description": "unknown sequence, frame or view; no camera images"},
    409: {"model": ErrorOut, "description": "frame 0 has no pair"},
    422: {"model": ErrorOut, "description": "bad flow; gt flow off the twin"},
}


@router.get(
    "/api/sequences/{seq}/frames/{i}/camera/{view}.png",
    responses={200: {"content": {"image/png": {}}}, **ERRORS},
    response_class=Response,
    description="A camera view of frame i (pair (i-1, i)): image, optical_flow, "
    "reference_mask or motion_mask (PNG; masks white = 1 = static).",
)
def camera_view_png(
    frame: FrameDep,
    view: CameraViewDep,
    state: StateDep,
    request: Request,
    flow: Annotated[
        CameraFlow, Query(description="dis: OpenCV DIS; gt: the twin's ground-truth flow")
    ] = "dis",
) -> Response:
    state.camera.entry(frame.seq, frame.index, flow)  # frame 0, no camera: 4xx before the ETag
    etag = f'"{frame.seq}-{frame.index}-camera-{flow}-{view}"'
    headers = {"ETag": etag, "Cache-Control": "no-cache"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    png = state.camera.view_png(frame.seq, frame.index, view, flow=flow)
    return Response(png, media_type="image/png", headers=headers)
