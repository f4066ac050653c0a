"""Every error is JSON ``{"detail": ...}``; domain exceptions map to 4xx codes.

Routers let these propagate; the handlers below turn them into responses, so one table
says which failure is which status. Anything else is a bug and answers 500 with a JSON
body (and a logged traceback), never an HTML page.
"""

from __future__ import annotations

import logging
import math

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from app.camera import NoCamera
from app.catalogue import UnknownSequence
from app.jobs import JobConflict
from app.model_store import BadSaveName, SaveConflict, SaveFailed, SaveRefused
from app.state import FrameOutOfRange, NoPair
from app.views import ViewUnavailable
from app.work import UnknownWork, WorkBusy
from flowcore.errors import FlowvizError

log = logging.getLogger("flowviz.app")

# exception type -> HTTP status, most specific first
STATUS: tuple[tuple[type[BaseException], int], ...] = (
    (UnknownSequence, 404),
    (FrameOutOfRange, 404),
    (ViewUnavailable, 404),
    (NoCamera, 404),
    (UnknownWork, 404),
    (WorkBusy, 503),  # the long-work queue is full: try again later
    (NoPair, 409),
    (JobConflict, 409),
    (SaveConflict, 409),  # the target exists or is the loaded checkpoint
    (BadSaveName, 422),
    (SaveFailed, 507),  # a full disk, or the save folder's quota reached
    (SaveRefused, 422),  # no name, outside the save folder, a wrong suffix, no folder
    (FlowvizError, 422),  # bad data on disk or a bad checkpoint: the message names the file
)


def install_error_handlers(app: FastAPI) -> None:
    for exc_type, status in STATUS:
        app.add_exception_handler(exc_type, _handler(status))
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(Exception, _internal)


def _handler(status: int):
    async def handle(request: Request, exc: Exception) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status)

    return handle


MAX_ERRORS = 20  # errors listed in a 422; the rest are counted
MAX_ECHO_CHARS = 80  # an echoed ``input`` longer than this (as JSON) is cut to a string


async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
    # FastAPI's own handler echoes the whole input once per error, and an input of NaN
    # (valid for Python's JSON parser) would make the error response itself unencodable:
    # a 500 for a bad request. Formatted in a worker thread, so a large body's many errors
    # never hold the event loop (the body itself is capped by app.security).
    detail = await run_in_threadpool(format_errors, exc.errors())
    return JSONResponse({"detail": detail}, status_code=422)


def format_errors(errors) -> list:
    """At most :data:`MAX_ERRORS` errors, each echoed ``input`` shortened, all JSON-safe."""
    errors = list(errors)
    out = []
    for err in errors[:MAX_ERRORS]:
        err = dict(err)
        if "input" in err:
            err["input"] = _short(err["input"])
        if "ctx" in err and len(repr(err["ctx"])) > 4 * MAX_ECHO_CHARS:
            err["ctx"] = _short(repr(err["ctx"]))
        out.append(_json_safe(jsonable_encoder(err)))
    if len(errors) > MAX_ERRORS:
        out.append(
            {
                "type": "too_many_errors",
                "loc": ["body"],
                "msg": f"{len(errors) - MAX_ERRORS} more errors not listed",
            }
        )
    return out


def _short(value):
    """``value`` when short; else the start of its text and its length."""
    if value is None or isinstance(value, (bool, int, float)):
        return value
    text = value if isinstance(value, str) else repr(value)
    if len(text) <= MAX_ECHO_CHARS:
        return value if isinstance(value, (str, dict, list, tuple)) else text
    return f"{text[:MAX_ECHO_CHARS]}... ({len(text):,} characters)"


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


async def _internal(request: Request, exc: Exception) -> JSONResponse:
    log.error("internal error on %s %s", request.method, request.url.path, exc_info=exc)
    return JSONResponse({"detail": f"internal error: {type(exc).__name__}"}, status_code=500)
