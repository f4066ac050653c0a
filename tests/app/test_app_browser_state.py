"""In Chromium: the page follows the one shared state (change feed) on the three kinds of
data a user has: a KITTI odometry folder without poses, a KITTI raw drive and a twin, all
served by one server (the twins beside a KITTI root are ``twin-NN``) and switched between
without a restart. Then /docs offline, and Save as with an empty name.

The KITTI folders are written by the test into tmp_path (the small street's scans, as in
test_app_kitti_layouts). Skipped where /usr/bin/chromium is absent.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import httpx
import numpy as np
import pytest
from appfixtures import small_pipeline
from test_app_browser import ARGS, CHROMIUM, SCREENSHOTS, free_port, wait_images
from test_app_kitti_layouts import DRIVE, N, write_kitti

pytestmark = [
    pytest.mark.slow,
    pytest.mark.browser,
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason="needs /usr/bin/chromium (apt-get install chromium)"
    ),
]
VIEWS = ["scene_flow", "count"]


@pytest.fixture
def live_kitti(tmp_path: Path):
    from app.bootstrap import build_services
    from app.config import CacheLimits, ServeConfig
    from app.model_store import ModelOrigin
    from app.server import AppServer

    root = write_kitti(tmp_path / "kitti")
    config = ServeConfig(
        seq="11",
        data_root=root,
        cache=CacheLimits(max_entries=16, max_mb=256.0),
        save_dir=tmp_path,
        port=free_port(),
        viser_port=free_port(),
    )
    services = build_services(
        config,
        pipeline=small_pipeline(),
        origin=ModelOrigin(None, untrained=True),
        camera_network=None,
    )  # the default opener: the real KITTI readers
    server = AppServer(services, dataclasses.replace(config))
    server.start()
    yield server
    server.stop()


def _text_has(page, selector: str, text: str, timeout: int = 60_000) -> None:
    page.wait_for_function(
        "([sel, text]) => (document.querySelector(sel) || {}).textContent?.includes(text)",
        arg=[selector, text],
        timeout=timeout,
    )


def _on_frame(page, seq: str, frame: int) -> None:
    page.wait_for_function(
        """([seq, frame]) => { const i = document.getElementById('view-count');
            return document.getElementById('seq').value === seq && i !== null
                && i.src.includes(`/sequences/${seq}/frames/${frame}/`); }""",
        arg=[seq, frame],
        timeout=120_000,
    )
    wait_images(page, VIEWS)


def test_the_page_follows_the_shared_state_on_kitti_raw_and_twin(live_kitti):
    from playwright.sync_api import sync_playwright

    base = live_kitti.urls[0].rstrip("/")
    state = live_kitti.state
    api = httpx.Client(base_url=base, timeout=120)  # another client of the API
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1250})
            page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
            page.goto(base + "/")

            # -- the odometry folder without poses ---------------------------------------
            _on_frame(page, "11", 1)
            options = page.locator("#seq option").evaluate_all("os => os.map(o => o.value)")
            assert {"11", DRIVE, "twin-09"} <= set(options)
            _text_has(page, "#metrics-note", "no per-point flow ground truth")
            _text_has(page, "#metrics-note", "poses/11.txt: does not exist")

            # a weight set elsewhere moves the page's slider and reloads its numbers; the
            # views do not depend on a weight's size (views_token), so no image reloads
            wait_images(page, VIEWS)
            src = page.get_attribute("#view-scene_flow", "src")
            numbers = page.inner_text("#numbers")
            assert api.put("/api/loss-weights", json={"w_spatial": 0.5}).status_code == 200
            page.wait_for_function(
                "Math.abs(+document.getElementById('w-w_spatial').value - Math.log10(0.5)) < 0.03"
            )
            _text_has(page, "#wv-w_spatial", "0.50")
            page.wait_for_function(
                "(old) => document.getElementById('numbers').innerText !== old", arg=numbers
            )
            assert page.get_attribute("#view-scene_flow", "src") == src
            wait_images(page, VIEWS)
            assert live_kitti.viewer.gui.weight_sliders["w_spatial"].value == pytest.approx(
                math.log10(0.5), abs=0.03
            )

            # finetune settings, then a finetune and a reset from the API: model version,
            # job and images follow
            assert api.put("/api/finetune/settings", json={"steps": 3}).status_code == 200
            page.wait_for_function("document.getElementById('ft-steps').value === '3'")
            job = api.post("/api/finetune", json={"steps": 1, "frame": 1}).json()
            _text_has(page, "#ft-status", f"job {job['id']}: done", timeout=180_000)
            _text_has(page, "#model-line", "model v1 (finetuned)")
            page.wait_for_function(
                "document.getElementById('view-scene_flow').src.includes('t=m1-')", timeout=60_000
            )
            assert api.post("/api/model/reset").status_code == 200
            _text_has(page, "#model-line", "model v2 ")
            page.wait_for_function(
                "document.getElementById('view-scene_flow').src.includes('t=m2-')", timeout=60_000
            )
            wait_images(page, VIEWS)
            assert state.model_version == 2

            # the trajectory: the network's odometry beside KISS-ICP's, as a job
            page.click("#traj-compute")
            _text_has(page, "#traj-status", "KISS-ICP (blue) frames 0..1", timeout=120_000)
            _text_has(page, "#traj-status", "no reference poses")
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            page.locator("#side").screenshot(path=str(SCREENSHOTS / "kitti11-noposes-side.png"))

            # -- a raw drive: switched from the page's dropdown --------------------------
            page.select_option("#seq", DRIVE)
            _on_frame(page, DRIVE, 1)
            assert state.current.seq == DRIVE
            assert live_kitti.viewer.gui.frame_slider.max == N - 1
            page.click("#next")
            _on_frame(page, DRIVE, 2)
            page.click("#traj-compute")
            _text_has(page, "#traj-status", "estimated (orange) frames 0..2", timeout=120_000)
            assert "no reference poses" not in page.inner_text("#traj-status")  # oxts poses

            # -- a twin: switched by another client; the page follows --------------------
            assert api.put("/api/current", json={"seq": "twin-09"}).status_code == 200
            _on_frame(page, "twin-09", 1)
            # the numbers come with the pair's analysis (the refinement included), which
            # may land after the frame's first image: wait for the twin's, not the drive's
            page.wait_for_function(
                "() => { const t = document.querySelector('#numbers').innerText;"
                " return t.includes('epe_static_m')"
                " && !t.includes('no per-point flow ground truth'); }",
                timeout=120_000,
            )

            # -- Save as with no name: a sentence, not pydantic's JSON --------------------
            page.fill("#save-path", "")
            page.click("#save")
            _text_has(page, "#save-status", "give a file name")
            assert "[{" not in page.inner_text("#save-status")

            # -- /docs with every request off this server refused: it still renders -------
            outside: list[str] = []

            def local_only(route):
                if route.request.url.startswith(base):
                    return route.continue_()
                outside.append(route.request.url)
                return route.abort()

            docs = browser.new_page()
            docs.route("**/*", local_only)
            docs.goto(base + "/docs")
            docs.wait_for_selector(".opblock", timeout=60_000)
            assert docs.get_by_text("/api/changes").count() >= 1
            assert not outside, outside
        finally:
            browser.close()
            api.close()
    assert not errors, errors
    assert np.isfinite(state.trajectory("11").kiss_icp.positions).all()
