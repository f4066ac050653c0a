"""Build the FastAPI app around a state object (thin: routers and handlers do the work)."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app.config import ServeConfig
from app.errors import install_error_handlers
from app.routers import (
    camera,
    changes,
    current,
    docs,
    extract,
    finetune,
    frames,
    health,
    legend,
    loss_weights,
    model,
    page,
    sequences,
    trajectory,
)
from app.routers.page import STATIC_DIR
from app.security import GuardPolicy, RequestGuard
from app.services import Services
from flowcore import __version__


def create_app(
    services: Services, *, viewer_port: int | None = None, policy: GuardPolicy | None = None
) -> FastAPI:
    """The app around ``services``; ``policy`` (default: from the state's config: its host, ``allow_hosts`` and
    token) is the request guard of :mod:`app.security`."""
    app = FastAPI(
        title="flowviz",
        version=__version__,
        description="Self-supervised scene flow on lidar grid maps and camera images: views, "
        "results, loss weights, finetuning.",
        docs_url=None,  # served offline by app.routers.docs
        redoc_url=None,
    )
    policy = policy or guard_policy(services.state.config)
    app.state.flowviz = services
    app.state.viewer_port = viewer_port
    for r in (
        health,
        sequences,
        frames,
        camera,
        trajectory,
        current,
        changes,
        legend,
        loss_weights,
        finetune,
        model,
        extract,
        page,
        docs,
    ):
        app.include_router(r.router)
    install_error_handlers(app)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.mount(docs.ASSETS_URL, docs.assets(), name="docs-assets")
    app.add_middleware(RequestGuard, policy=policy)
    return app


def guard_policy(config: ServeConfig) -> GuardPolicy:
    """The request guard a ``flowviz serve`` config asks for: its host, ``--allow-host``s
    and token."""
    return GuardPolicy.for_bind(config.host, config.allow_hosts, config.token)
