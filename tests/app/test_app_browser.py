"""End to end in a real browser: the page and the viewer, frame moves, images change, finetune.

Playwright drives Debian's Chromium (skipped where /usr/bin/chromium is absent). The real
servers (uvicorn + viser, one state) run in this process on free ports. By default they
serve the small synthetic street; with ``FLOWVIZ_BROWSER_TWIN=1`` they serve twin 09 with
the shipped checkpoint: the screenshots in ``docs/screenshots/`` are named after the scene
(``street-*.png`` from a plain test run, ``twin09-*.png`` for the docs).
"""

from __future__ import annotations

import base64
import dataclasses
import os
import socket
import tempfile
import time
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
# docs/screenshots is refreshed only when asked (FLOWVIZ_SCREENSHOTS=docs); a plain test run
# writes them to a temp folder, so running the tests never dirties the checkout.
SCREENSHOTS = (
    Path(__file__).resolve().parents[2] / "docs" / "screenshots"
    if os.environ.get("FLOWVIZ_SCREENSHOTS") == "docs"
    else Path(tempfile.gettempdir()) / "flowviz-screenshots"
)
ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.browser,
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason="needs /usr/bin/chromium (apt-get install chromium)"
    ),
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def live(tmp_path):
    from app.server import AppServer

    if os.environ.get("FLOWVIZ_BROWSER_TWIN") == "1":
        from app.bootstrap import build_services
        from app.config import ServeConfig

        services = build_services(ServeConfig(seq="09", save_dir=tmp_path))
    else:
        from appfixtures import make_services

        services = make_services(save_dir=tmp_path)
    config = dataclasses.replace(services.state.config, port=free_port(), viser_port=free_port())
    server = AppServer(services, config)
    server.tag = "twin09" if os.environ.get("FLOWVIZ_BROWSER_TWIN") == "1" else "street"
    server.start()
    yield server
    server.stop()


def image_bytes(page, selector: str) -> bytes:
    b64 = page.evaluate(
        """async (sel) => {
            const img = document.querySelector(sel);
            const r = await fetch(img.src);
            const buf = new Uint8Array(await r.arrayBuffer());
            let s = ""; for (const b of buf) s += String.fromCharCode(b);
            return btoa(s);
        }""",
        selector,
    )
    return base64.b64decode(b64)


def wait_images(page, names) -> None:
    page.wait_for_function(
        """(names) => names.every((n) => { const i = document.getElementById('view-' + n);
            return i && i.complete && i.naturalWidth > 0; })""",
        arg=list(names),
        timeout=120_000,
    )


def test_page_and_viewer_in_chromium(live):
    from playwright.sync_api import sync_playwright

    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page_url, viewer_url = live.urls
    state = live.state
    logs: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        try:
            ctx = browser.new_context(viewport={"width": 1600, "height": 1250})
            viewer = ctx.new_page()
            viewer.on("console", lambda m: logs.append(f"viewer {m.type}: {m.text}"))
            viewer.on("pageerror", lambda e: logs.append(f"viewer pageerror: {e}"))
            viewer.goto(viewer_url)
            viewer.wait_for_selector("canvas", timeout=60_000)

            page = ctx.new_page()
            page.on("console", lambda m: logs.append(f"page {m.type}: {m.text}"))
            page.on("pageerror", lambda e: logs.append(f"page pageerror: {e}"))
            page.goto(page_url)
            views = ["scene_flow", "compensated_flow", "motion_mask", "count"]
            wait_images(page, views)
            start = state.current.frame
            before = {v: image_bytes(page, f"#view-{v}") for v in views}
            assert all(b[:8] == b"\x89PNG\r\n\x1a\n" for b in before.values())

            # move the frame on the page: the state (and so the viewer) follows
            page.click("#next")
            page.wait_for_function(
                f"document.getElementById('frame-label').textContent.startsWith('frame {start + 1} ')"
            )
            assert state.current.frame == start + 1
            wait_images(page, views)
            page.wait_for_function(
                f"document.getElementById('view-count').src.includes('/frames/{start + 1}/')",
                timeout=60_000,
            )
            after = {v: image_bytes(page, f"#view-{v}") for v in views}
            assert after["count"] != before["count"] and after["scene_flow"] != before["scene_flow"]

            # the viewer shows the same frame: its GUI prints it, its slider follows
            deadline = time.monotonic() + 60
            while live.viewer.scene.drawn_frame != start + 1 and time.monotonic() < deadline:
                time.sleep(0.1)
            assert live.viewer.gui.frame_slider.value == start + 1
            viewer.wait_for_function(
                f"document.body.innerText.includes('frame {start + 1} of')", timeout=60_000
            )

            # and the other way: a frame set elsewhere reaches the page through the long-poll
            state.set_current(frame=start + 2)
            page.wait_for_function(
                f"document.getElementById('frame-label').textContent.startsWith('frame {start + 2} ')",
                timeout=60_000,
            )
            wait_images(page, views)
            page.frame_locator("#viewer").locator("canvas").first.wait_for(timeout=60_000)
            page.locator("#viewer").scroll_into_view_if_needed()
            page.wait_for_timeout(2000)
            page.evaluate("window.scrollTo(0, 0)")
            page.wait_for_timeout(300)
            page.screenshot(path=str(SCREENSHOTS / f"{live.tag}-dashboard.png"), full_page=True)
            viewer.wait_for_timeout(1500)
            viewer.screenshot(path=str(SCREENSHOTS / f"{live.tag}-viewer.png"))

            # one finetune step from the page
            page.fill("#ft-steps", "2")
            page.click("#ft-run")
            page.wait_for_function(
                "document.getElementById('ft-status').textContent.includes(': done')",
                timeout=180_000,
            )
            terms = page.inner_text("#ft-terms")
            assert "before" in terms and "after" in terms and "total" in terms
            assert state.model_info().finetuned
            page.locator("#tune").screenshot(path=str(SCREENSHOTS / f"{live.tag}-finetune.png"))
        finally:
            browser.close()
    webgl = [m for m in logs if "webgl" in m.lower()]
    bad = [
        m
        for m in webgl
        if m.startswith("viewer error")
        or "contextcreationfailed: true" in m.lower()
        or "webgl support: false" in m.lower()
    ]
    assert not bad, bad
    assert any("webgl support: true" in m.lower() for m in webgl), logs  # viser reports its context
    errors = [m for m in logs if "pageerror" in m]
    assert not errors, errors


@pytest.fixture
def live_twin():
    from appfixtures import make_twin_services

    from app.server import AppServer

    services = make_twin_services()
    config = dataclasses.replace(services.state.config, port=free_port(), viser_port=free_port())
    server = AppServer(services, config)
    server.start()
    yield server
    server.stop()


def test_camera_row_in_chromium(live_twin):
    """Twin 09's camera views beside the grid views: loaded, switched to gt flow, following
    the frame."""
    from playwright.sync_api import sync_playwright

    page_url, _ = live_twin.urls
    camera = ["image", "optical_flow", "reference_mask", "motion_mask"]
    loaded = """(names) => names.every((n) => { const i = document.getElementById('camera-' + n);
        return i && i.complete && i.naturalWidth === 621 && i.naturalHeight === 188; })"""
    logs: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1250})
            page.on("pageerror", lambda e: logs.append(f"page pageerror: {e}"))
            page.goto(page_url)
            page.wait_for_function(loaded, arg=camera, timeout=120_000)
            assert not page.locator("#camera-section").is_hidden()
            assert page.locator("#camera-flow option").all_inner_texts() == ["dis", "gt"]
            src = page.get_attribute("#camera-optical_flow", "src")
            assert "/camera/optical_flow.png?flow=dis" in src
            dis = image_bytes(page, "#camera-optical_flow")
            page.select_option("#camera-flow", "gt")
            page.wait_for_function(
                "document.getElementById('camera-optical_flow').src.includes('flow=gt')"
            )
            page.wait_for_function(loaded, arg=camera, timeout=120_000)
            assert image_bytes(page, "#camera-optical_flow") != dis
            frame = live_twin.state.current.frame
            page.click("#next")
            page.wait_for_function(
                f"document.getElementById('camera-image').src.includes('/frames/{frame + 1}/')",
                timeout=60_000,
            )
            page.wait_for_function(loaded, arg=camera, timeout=120_000)
            page.locator("#camera-section").screenshot(
                path=str(SCREENSHOTS / "twin09-camera-row.png")
            )
        finally:
            browser.close()
    assert not logs, logs
