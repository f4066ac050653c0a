"""GET /api/sequences and /api/sequences/{seq}: what can be served, and its views."""

from __future__ import annotations

from fastapi import APIRouter

from app.camera import CAMERA_VIEWS
from app.deps import CameraDep, SeqDep, StateDep
from app.schemas import ErrorOut, SequenceDetail, SequenceSummary
from app.views import FLOW_VIEWS, LAYER_VIEWS, LEGENDS, MASK_VIEWS

router = APIRouter(tags=["sequences"])


@router.get("/api/sequences", response_model=list[SequenceSummary])
def list_sequences(state: StateDep) -> list[SequenceSummary]:
    cat = state.catalogue
    cur = state.current.seq
    return [
        SequenceSummary(
            seq=s,
            source=cat.entry(s).source,
            frames=len(cat.open(s)) if cat.is_open(s) else None,
            current=s == cur,
        )
        for s in cat.ids()
    ]


@router.get(
    "/api/sequences/{seq}", response_model=SequenceDetail, responses={404: {"model": ErrorOut}}
)
def sequence_detail(seq: SeqDep, state: StateDep, camera: CameraDep) -> SequenceDetail:
    source = state.catalogue.entry(seq).source
    flows = [v for v in FLOW_VIEWS if v != "gt_flow" or source == "twin"]
    has_camera = camera.has_camera(seq)
    return SequenceDetail(
        seq=seq,
        source=source,
        frames=len(state.sequence(seq)),
        first_pair_frame=1,
        views=[*flows, *MASK_VIEWS, *LAYER_VIEWS],
        legends=sorted(LEGENDS),
        camera_views=list(CAMERA_VIEWS) if has_camera else [],
        camera_flows=camera.flows(seq),  # default first; model with a camera network
    )
