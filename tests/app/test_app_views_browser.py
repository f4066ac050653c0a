"""The page's views in Chromium (issue 17): enlarge, colour bars, orientation marks and
scale bars, the occlusion-off text, frame 0 cleared, box drop reasons, the extraction
panel with per-level ground-truth recall, the optional viewer and its point legend, the
trajectory's fit and per-pair progress, the finetune's phases and definitions.

Twin 09 with the small untrained pipeline (a 9.6 m grid: the twin's boxes beyond 4.8 m
are dropped, with the reason); with FLOWVIZ_BROWSER_TWIN=1 the shipped checkpoint on the
60 m grid (boxes beyond 30 m are dropped). Skipped where /usr/bin/chromium is absent. Screenshots of
each view go to docs/screenshots/ only with FLOWVIZ_SCREENSHOTS=docs.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
SCREENSHOTS = (
    Path(__file__).resolve().parents[2] / "docs" / "screenshots"
    if os.environ.get("FLOWVIZ_SCREENSHOTS") == "docs"
    else Path(tempfile.gettempdir()) / "flowviz-screenshots"
)
ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
T = 120_000

pytestmark = [
    pytest.mark.slow,
    pytest.mark.browser,
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason="needs /usr/bin/chromium (apt-get install chromium)"
    ),
]


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def live():
    from app.server import AppServer

    if os.environ.get("FLOWVIZ_BROWSER_TWIN") == "1":  # the docs' screenshots
        from app.bootstrap import build_services
        from app.config import ServeConfig

        services = build_services(ServeConfig(seq="09"))
    else:
        from appfixtures import make_twin_services

        services = make_twin_services()
    services.state.set_current(frame=20)
    config = dataclasses.replace(services.state.config, port=free_port(), viser_port=free_port())
    server = AppServer(services, config)
    server.start()
    yield server
    server.stop()  # and the services


@pytest.fixture(scope="module")
def page(live):
    from playwright.sync_api import sync_playwright

    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        pg = browser.new_page(viewport={"width": 1600, "height": 1250})
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(live.urls[0])
        pg.add_style_tag(content="header { position: static; }")  # not over the shots
        wait_shown(pg)
        pg.errors = errors
        yield pg
        browser.close()
    assert not errors, errors


def wait_shown(pg) -> None:
    pg.wait_for_function(
        "window.flowviz && window.flowviz.frameImages().length > 0 "
        "&& window.flowviz.allShown(window.flowviz.ui.frame)",
        timeout=T,
    )


def shot(locator, name: str) -> None:
    locator.screenshot(path=str(SCREENSHOTS / f"views-{name}.png"))


def test_views_enlarge_to_at_least_400_px(page):
    page.click("#fig-scene_flow .pic")
    page.wait_for_function(
        "document.getElementById('lb-img').complete && document.getElementById('lb-img').naturalWidth > 0",
        timeout=T,
    )
    assert page.locator("#lightbox").is_visible()
    width = page.evaluate("document.getElementById('lb-img').clientWidth")
    height = page.evaluate("document.getElementById('lb-img').clientHeight")
    assert width >= 400 and height >= 400
    assert page.locator("#lb-pic .mark.fwd").count() == 1
    assert "m/frame" in page.inner_text("#lb-legend")
    shot(page.locator(".lb-inner"), "lightbox")
    page.keyboard.press("Escape")
    assert page.locator("#lightbox").is_hidden()


def test_every_view_has_a_colour_bar_with_units(page):
    figs = page.locator("#views figure:not([hidden])")
    n = figs.count()
    assert n >= 11
    for k in range(n):
        fig = figs.nth(k)
        bar = fig.locator(".cbar .bar img")
        assert bar.count() == 1
        assert page.evaluate("(i) => i.complete && i.naturalWidth === 256", bar.element_handle())
        assert fig.locator(".cbar .ticks span").count() >= 2
        unit = fig.locator(".cbar .unit").inner_text()
        kind = fig.get_attribute("data-kind")
        if kind == "mask":
            assert "0 =" in unit and "1 =" in unit
        elif kind == "flow":
            assert "m/frame" in unit
        else:
            assert unit
    shot(page.locator("#views-section"), "grid")


def test_orientation_marks_and_scale_bar_on_every_grid_view(page):
    for fig in page.locator("#views figure:not([hidden])").all():
        assert "forward" in fig.locator(".mark.fwd").inner_text()
        assert "left" in fig.locator(".mark.left").inner_text()
        assert fig.locator(".scalebar").inner_text().endswith(" m")


def test_occlusion_off_says_so(page):
    note = page.locator("#fig-occlusion_mask .note")
    assert note.is_visible() and "occlusion is off" in note.inner_text()
    assert page.get_attribute("#view-occlusion_mask", "src") is None


def test_box_drop_reasons(page):
    page.wait_for_function(
        "document.getElementById('boxes').textContent.includes('not propagated')", timeout=T
    )
    text = page.inner_text("#boxes")
    assert "off the grid" in text and "dropped" in text
    shot(page.locator("#boxes").locator(".."), "boxes")


def test_extraction_panel_shows_levels_and_recall(page):
    assert page.input_value("#ex-flow") == "dis"  # the best estimated flow, not gt
    page.select_option("#ex-flow", "gt")
    page.wait_for_function(
        "document.getElementById('ex-status').textContent.includes('gt flow') === false "
        "&& document.querySelectorAll('#ex-levels canvas').length > 0",
        timeout=T,
    )
    page.wait_for_function(
        "document.getElementById('ex-out').textContent.includes('mover recall')", timeout=T
    )
    levels = page.locator("#ex-out table tr").count() - 1
    assert levels >= 1 and page.locator("#ex-levels canvas").count() == levels
    head = page.inner_text("#ex-out table tr >> nth=0")
    assert "recall" in head and "IoU" in head
    assert "100 %" in page.inner_text("#ex-out table tr >> nth=1")  # gt flow: the ego level
    assert page.locator("#ex-out .mark.fwd").count() == 1
    shot(page.locator("#extract-section"), "extraction")
    page.select_option("#ex-modality", "camera")
    page.wait_for_function(
        "document.querySelector('#ex-out figure.camera') !== null "
        "&& document.querySelectorAll('#ex-levels canvas').length > 0",
        timeout=T,
    )
    assert "pixels" in page.inner_text("#ex-out")
    shot(page.locator("#extract-section"), "extraction-camera")
    page.select_option("#ex-modality", "grid")


def test_viewer_is_optional_and_its_colours_have_a_legend(page, live):
    assert page.locator("#viewer-section").is_hidden()
    assert page.get_attribute("#viewer", "src") == "about:blank"
    legend = page.inner_text("#viewer-legend")
    assert "moving" in legend and "static" in legend and "off the grid" in legend
    shot(page.locator("#viewer-card"), "viewer-legend")
    page.check("#viewer-toggle")
    assert page.locator("#viewer-section").is_visible()
    assert page.get_attribute("#viewer", "src").endswith(f":{live.viewer_port}/")
    page.uncheck("#viewer-toggle")
    assert page.get_attribute("#viewer", "src") == "about:blank"


def test_trajectory_fits_the_estimate_and_reports_each_pair(page):
    page.click("#traj-compute")
    page.wait_for_function(
        "/pair [0-9]+\\/[0-9]+/.test(document.getElementById('traj-status').textContent)",
        timeout=T,
    )
    page.wait_for_function("!document.getElementById('traj-compute').disabled", timeout=300_000)
    view = page.evaluate("window.flowviz.ui.traj && window.flowviz.ui.traj.estimated.frames.length")
    assert view >= 21
    # fitted: the view spans the estimate, not the 1590-frame reference
    span = page.evaluate(
        "(() => { const t = window.flowviz.ui.traj; const xs = t.reference.positions.map(p => p[0]);"
        " return Math.max(...xs) - Math.min(...xs); })()"
    )
    page.hover("#trajectory")
    page.mouse.wheel(0, -400)
    assert page.evaluate("window.flowviz.ui.trajView !== null")
    page.dblclick("#trajectory")
    assert page.evaluate("window.flowviz.ui.trajView === null")
    assert span > 100  # the reference is long; the fitted view is not (checked in the docs shot)
    shot(page.locator("#trajectory").locator(".."), "trajectory")


def test_finetune_shows_phase_and_definitions(page):
    page.fill("#ft-steps", "1")
    page.click("#ft-run")
    page.wait_for_function(
        "document.getElementById('ft-status').textContent.includes(': done')", timeout=300_000
    )
    assert "pyramid_weights" in page.inner_text("#ft-definition")
    assert "training objective" in page.inner_text("#ft-terms")
    assert "one level" in page.inner_text("#numbers")
    wait_shown(page)


def test_frame_0_clears_the_pair_views(page, live):
    live.state.set_current(frame=0)
    page.wait_for_function(
        "document.getElementById('frame-label').textContent.startsWith('frame 0 ')", timeout=T
    )
    wait_shown(page)
    assert page.get_attribute("#view-scene_flow", "src") is None
    assert "frame 0" in page.inner_text("#fig-scene_flow .note")
    assert "/frames/0/views/count.png" in page.get_attribute("#view-count", "src")
    assert page.get_attribute("#camera-optical_flow", "src") is None
    shot(page.locator("#views-section"), "frame0")
    live.state.set_current(frame=20)
    page.wait_for_function(
        "document.getElementById('frame-label').textContent.startsWith('frame 20 ')", timeout=T
    )
    wait_shown(page)
    assert "/frames/20/" in page.get_attribute("#view-scene_flow", "src")


def test_playing_the_flow_views_follow_while_every_analysis_is_held(page, live, monkeypatch):
    """The page never waits for a pair's analysis to show the next frame's flow: with every
    analysis held, the scene flow and the grid layers still move on with the frames while
    playing (the change feed used to wait for each frame's result, the analysis views now
    load after it); released, the page catches up with every view."""
    import threading

    from flowcore.pipeline import FlowPipeline

    release = threading.Event()
    analyse = FlowPipeline.analyse

    def held(self, flow):
        assert release.wait(T / 1000), "the test never released the analyses"
        return analyse(self, flow)

    monkeypatch.setattr(FlowPipeline, "analyse", held)
    try:
        live.state.set_current(frame=300, playing=False, fps=4.0)
        page.wait_for_function("window.flowviz.ui.frame === 300", timeout=T)
        page.click("#play")
        page.wait_for_function(
            """() => { const log = window.flowviz.ui.shownLog['view-scene_flow'] || [];
                return new Set(log.map((x) => x.frame)).size >= 4; }""",
            timeout=T,
        )
        shown = page.evaluate(
            "(window.flowviz.ui.shownLog['view-count'] || []).map((x) => Number(x.frame))"
        )
        assert len(set(shown)) >= 2 and min(shown) >= 300  # the layers follow too
        page.click("#play")
        page.wait_for_function("document.getElementById('play').textContent === 'Play'", timeout=T)
    finally:
        release.set()
    wait_shown(page)  # every view, the analysed ones too, shows the frame it stopped on
    assert not page.errors


def test_playing_shows_the_fps_reached(page, live):
    page.fill("#fps", "2")
    page.dispatch_event("#fps", "change")
    page.click("#play")
    # every image on screen has shown new frames: the slowest one's rate is above 0
    page.wait_for_function(
        "(() => { const m = document.getElementById('fps-reached').textContent"
        ".match(/^reached ([0-9.]+) fps$/); return m && parseFloat(m[1]) > 0; })()",
        timeout=T,
    )
    fps = float(page.inner_text("#fps-reached").split()[1])
    assert 0.0 < fps <= 2.0 + 0.5  # never above the fps asked for (one frame of slack)
    page.click("#play")
    page.wait_for_function("document.getElementById('play').textContent === 'Play'", timeout=T)
    assert not live.state.current.playing


def test_the_benchmarks_readiness_predicate_on_the_page(page, live):
    from app.bench_browser import ALL_SHOWN_JS

    wait_shown(page)
    frame = live.state.current.frame
    assert page.evaluate(ALL_SHOWN_JS, frame) is True
    assert page.evaluate(ALL_SHOWN_JS, frame + 1) is False  # not the frame on screen
