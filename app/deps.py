"""Typed dependencies: the services, the plain state, and path parameters checked against
what exists.

Routes receive the services (:mod:`app.services`) and the state they are built around
(``StateDep``, ``CameraDep``, ``FinetuneDep``), never build them: routes -> services ->
plain state.

A sequence id must match the id pattern (length-limited) and then be in the catalogue; a
frame index must be an int in range; a view must be one of the fixed names. Only then does
a request reach the state, so nothing a client types reaches the file system unchecked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request

from app.camera import CAMERA_VIEWS, CameraStore
from app.catalogue import UnknownSequence
from app.finetune import Finetuner
from app.services import Services
from app.state import AppState, FrameOutOfRange
from app.views import LEGENDS, VIEW_NAMES


def get_services(request: Request) -> Services:
    return request.app.state.flowviz


ServicesDep = Annotated[Services, Depends(get_services)]


def get_state(services: ServicesDep) -> AppState:
    return services.state


StateDep = Annotated[AppState, Depends(get_state)]


def get_camera(services: ServicesDep) -> CameraStore:
    return services.camera


CameraDep = Annotated[CameraStore, Depends(get_camera)]


def get_finetuner(services: ServicesDep) -> Finetuner:
    return services.finetune


FinetuneDep = Annotated[Finetuner, Depends(get_finetuner)]

SeqParam = Annotated[
    str, Path(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$", description="sequence id")
]
FrameParam = Annotated[int, Path(ge=0, le=10_000_000, description="frame index")]
ViewParam = Annotated[
    str, Path(min_length=1, max_length=64, description="view name (see /api/sequences/{seq})")
]
LegendParam = Annotated[str, Path(min_length=1, max_length=32, description="legend name: flow")]


@dataclass(frozen=True)
class FrameRef:
    seq: str
    index: int


def get_seq(seq: SeqParam, state: StateDep) -> str:
    try:
        state.catalogue.entry(seq)
    except UnknownSequence as exc:
        raise HTTPException(404, str(exc)) from None
    return seq


SeqDep = Annotated[str, Depends(get_seq)]


def get_frame(seq: SeqDep, i: FrameParam, state: StateDep) -> FrameRef:
    try:
        state.check_frame(seq, i)
    except FrameOutOfRange as exc:
        raise HTTPException(404, str(exc)) from None
    return FrameRef(seq, i)


FrameDep = Annotated[FrameRef, Depends(get_frame)]


def _known(value: str, names, what: str) -> str:
    """``value`` if it is one of ``names``, else a 404 naming the known ones."""
    if value not in names:
        raise HTTPException(
            404, f"unknown {what} {value[:64]!r}; {what}s: {', '.join(sorted(names))}"
        )
    return value


def get_view(view: ViewParam) -> str:
    return _known(view, VIEW_NAMES, "view")


ViewDep = Annotated[str, Depends(get_view)]


def get_legend(name: LegendParam) -> str:
    return _known(name, LEGENDS, "legend")


LegendDep = Annotated[str, Depends(get_legend)]


def get_camera_view(view: ViewParam) -> str:
    return _known(view, CAMERA_VIEWS, "camera view")


CameraViewDep = Annotated[str, Depends(get_camera_view)]
