"""POST /api/extract: recursive moving-object extraction (DESIGN.md ``flowviz extract``).

flowcore has no extraction module yet; until it does this answers 501 with a JSON detail
(after validating the request, so malformed bodies are still 422).
"""

from __future__ import annotations

import importlib.util

from fastapi import APIRouter, HTTPException

from app.deps import StateDep
from app.schemas import ErrorOut, ExtractRequest

router = APIRouter(tags=["extract"])
EXTRACT_MODULE = "flowcore.extract"


@router.post(
    "/api/extract",
    responses={501: {"model": ErrorOut}, 404: {"model": ErrorOut}, 409: {"model": ErrorOut}},
)
def extract(body: ExtractRequest, state: StateDep) -> dict:
    seq = body.seq or state.current.seq
    state.catalogue.entry(seq)
    state.check_frame(seq, body.frame)
    if importlib.util.find_spec(EXTRACT_MODULE) is None:
        raise HTTPException(
            501, f"extraction is not available yet: flowcore has no {EXTRACT_MODULE} module"
        )
    raise HTTPException(501, f"extraction is not wired into the app yet ({EXTRACT_MODULE} exists)")
