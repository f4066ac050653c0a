"""/docs and /redoc load nothing from a CDN: every script and stylesheet is served here."""

from __future__ import annotations

import re

import pytest


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_docs_pages_use_only_local_assets(client, page):
    r = client.get(page)
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    urls = re.findall(r"""(?:src|href)=["']([^"']+)["']""", r.text)
    urls += re.findall(r"""url: ?["']([^"']+)["']""", r.text)
    assert urls, r.text[:500]
    assert not [u for u in urls if u.startswith(("http:", "https:", "//"))], urls
    for u in urls:
        got = client.get(u)
        assert got.status_code == 200 and got.content, u


def test_swagger_ui_bundle_is_version_5(client):
    """OpenAPI 3.1 (FastAPI's) needs Swagger UI 5."""
    js = client.get("/docs-assets/swagger-ui-bundle.js")
    assert js.status_code == 200 and re.search(rb'"5\.\d+\.\d+"', js.content)
    assert client.get("/openapi.json").json()["openapi"].startswith("3.1")
