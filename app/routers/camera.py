"""Camera views of a frame: ``GET /api/sequences/{seq}/frames/{i}/camera/{view}.png``.

Views (:mod:`app.camera`): ``image`` (frame i's left colour image), ``optical_flow`` (the
pair's flow, HSV with one fixed scale), ``reference_mask`` (the 8-point reference mask of
that flow, white = 1) and ``motion_mask`` (the static mask, white = static: weighted pixels
with the camera backend's learned motion mask >= 0.5 for ``model``, with the reference mask
>= 0.5 for ``dis`` and ``gt``). Frame i is the pair (i-1, i): frame 0 has none (409).
``?flow=model`` (the server's camera network; 422 without one), ``dis`` (OpenCV DIS) or
``gt`` (the twin's ground truth; 422 elsewhere); the default is ``model`` when the server
has a camera network, else ``dis``. A sequence without camera images or an unknown view is
a 404.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from app.camera import CameraFlow
from app.deps import CameraDep, CameraViewDep, FrameDep, StateDep
from app.schemas import ErrorOut

router = APIRouter(tags=["camera"])

ERRORS = {
    404: {"model": ErrorOut, "description": "unknown sequence, frame or view; no camera images"},
    409: {"model": ErrorOut, "description": "frame 0 has no pair"},
    422: {
        "model": ErrorOut,
        "description": "bad flow; gt flow off the twin; model flow without a camera network",
    },
}


@router.get(
    "/api/sequences/{seq}/frames/{i}/camera/{view}.png",
    responses={200: {"content": {"image/png": {}}}, **ERRORS},
    response_class=Response,
    description="A camera view of frame i (pair (i-1, i)): image, optical_flow, "
    "reference_mask or motion_mask (PNG; masks white = 1 = static; motion_mask of the model "
    "flow: the camera backend's learned mask).",
)
def camera_view_png(
    frame: FrameDep,
    view: CameraViewDep,
    state: StateDep,
    camera: CameraDep,
    request: Request,
    flow: Annotated[
        CameraFlow | None,
        Query(
            description="model: the server's camera network (422 without one); dis: OpenCV "
            "DIS; gt: the twin's ground-truth flow. Default: model when the server has a "
            "camera network (GET /api/sequences/{seq} camera_flows lists it first), else dis"
        ),
    ] = None,
) -> Response:
    # frame 0, no camera, model flow without a network: 4xx before the ETag
    flow = camera.entry(frame.seq, frame.index, flow).key.flow
    net = state.camera_network if flow == "model" else None
    source = flow if net is None else f"model.{net.sha256[:12]}"  # a new network: a new tag
    etag = f'"{frame.seq}-{frame.index}-camera-{source}-{view}"'
    headers = {"ETag": etag, "Cache-Control": "no-cache"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    png = camera.view_png(frame.seq, frame.index, view, flow=flow)
    return Response(png, media_type="image/png", headers=headers)
