"""GET /docs (Swagger UI) and /redoc (ReDoc), served offline.

FastAPI's default pages load Swagger UI and ReDoc from a CDN, so they are blank without a
network. Here ``create_app`` turns those off (``docs_url=None``, ``redoc_url=None``) and
these routes render FastAPI's own pages with the assets served from the installed
``fastapi-offline`` package (Swagger UI 5, ReDoc; MIT, the bundles' licences inside) at
``/docs-assets``, as FastAPI's "self-hosting JavaScript and CSS for docs" recipe does.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS_URL = "/docs-assets"
FAVICON = "/static/favicon.svg"
router = APIRouter(include_in_schema=False)


def assets_dir() -> Path:
    """The folder of Swagger UI's and ReDoc's files (swagger-ui-bundle.js, swagger-ui.css,
    redoc.standalone.js) inside the fastapi-offline package."""
    import fastapi_offline

    return Path(fastapi_offline.__file__).parent / "static"


def assets() -> StaticFiles:
    return StaticFiles(directory=assets_dir())


@router.get("/docs", response_class=HTMLResponse)
def swagger_ui(request: Request) -> HTMLResponse:
    return get_swagger_ui_html(
        openapi_url=request.app.openapi_url,
        title=f"{request.app.title} - API",
        swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
        swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
        swagger_favicon_url=FAVICON,
    )


@router.get("/redoc", response_class=HTMLResponse)
def redoc(request: Request) -> HTMLResponse:
    return get_redoc_html(
        openapi_url=request.app.openapi_url,
        title=f"{request.app.title} - API",
        redoc_js_url=f"{ASSETS_URL}/redoc.standalone.js",
        redoc_favicon_url=FAVICON,
        with_google_fonts=False,
    )
