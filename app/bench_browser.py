"""The browser part of ``flowviz bench app``: frame switches as a person feels them.

"Click next until every image shows", measured in Chromium (Playwright) on the served
page: the time from the click on the page's next button to the moment the frame label
reads the new frame and every image of the grid and camera views that is on screen (not
hidden, not cleared) has loaded its URL for that frame (``complete``, a non-zero natural
size), timed in the page with ``performance.now()``.

* **uncached**: frames never computed before (the pair, its PNGs and camera views are
  computed on the click: the server runs with ``prefetch_ahead=0``, so nothing is ready
  in advance), ``frames`` clicks on next;
* **cached**: the same frames again, stepping back (server cache and browser cache warm);
* each with the embedded 3D viewer **shown** (the page's toggle on, viser rendering with
  SwiftShader in the same browser) and **hidden**.

* **playback** (``play``): Play pressed on the page at 5 and at 10 fps, from frames not
  computed, with the server computing ahead as ``flowviz serve`` does (``prefetch_ahead``
  3) and the viewer hidden: after 10 s, each on-screen image's rate of new frames over
  the last 8 s as the page logs them (the slowest is what its "reached N fps" label
  says), and the frames per second the server moved.

Before the first click the page is left to settle (its extraction panel, which follows
the frame once it has stayed for a second, has run). Every run uses frames no other run
touched, so "uncached" is uncached for every run. With
``reference_page`` (a folder holding another version of the page, e.g. the main branch's
``static/``) the same runs are done on that page, served by the same server beside ours,
and the ratios page / reference are given. On a page without the viewer toggle "hidden"
means the viewer's section removed from the document.

Without Chromium at :data:`CHROMIUM` (or without Python Playwright) the part is skipped
and says so.
"""

from __future__ import annotations

import contextlib
import dataclasses
import socket
import statistics
import sys
from pathlib import Path

from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from app.config import ServeConfig

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]
TIMEOUT_MS = 180_000
PREFETCH = ServeConfig.prefetch_ahead  # what `flowviz serve` computes ahead while playing

# true when the page shows frame f with every on-screen image loaded for it
ALL_SHOWN_JS = """(f) => {
  const label = document.getElementById('frame-label');
  if (!label || !label.textContent.startsWith('frame ' + f + ' ')) return false;
  const imgs = [...document.querySelectorAll('#views img[id^="view-"], #camera-views img[id^="camera-"]')]
    .filter((i) => i.getAttribute('src') !== null && i.getClientRects().length > 0);
  if (!imgs.length) return false;
  return imgs.every((i) => i.getAttribute('src').includes('/frames/' + f + '/')
    && i.complete && i.naturalWidth > 0);
}"""

# the page is idle: its extraction panel (where it has one) has run on the first frame
SETTLED_JS = """() => { const s = document.getElementById('ex-status');
  return !s || (s.textContent !== '' && !s.textContent.startsWith('extracting')); }"""

# click a button and wait (in the page) until frame f shows: elapsed ms, or null (timeout)
CLICK_JS = (
    """async ([button, f, timeout]) => {
  const shown = """
    + ALL_SHOWN_JS
    + """;
  const t0 = performance.now();
  document.getElementById(button).click();
  for (;;) {
    if (shown(f)) return performance.now() - t0;
    if (performance.now() - t0 > timeout) return null;
    await new Promise((r) => setTimeout(r, 10));
  }
}"""
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stats(ms: list[float | None]) -> dict:
    done = [m for m in ms if m is not None]
    return {
        "median": round(statistics.median(done), 1) if done else None,
        "min": round(min(done), 1) if done else None,
        "max": round(max(done), 1) if done else None,
        "all": [None if m is None else round(m, 1) for m in ms],
        "timeouts": sum(m is None for m in ms),
    }


def _mount_reference(app, folder: Path) -> None:
    """Serve another version of the page at /reference/ (its /static/ links rewritten)."""
    html = (folder / "index.html").read_text().replace("/static/", "/reference-static/")

    @app.get("/reference/", include_in_schema=False)
    def reference_index() -> HTMLResponse:
        return HTMLResponse(html, headers={"Cache-Control": "no-cache"})

    app.mount("/reference-static", StaticFiles(directory=folder), name="reference-static")


def _one_run(browser, base: str, path: str, start: int, n: int, viewer: bool, state) -> dict:
    """One page version with the viewer shown or hidden: n uncached then n cached switches."""
    ctx = browser.new_context(viewport={"width": 1600, "height": 1250})
    errors: list[str] = []
    try:
        ctx.add_init_script(f"localStorage.setItem('flowviz.viewer', '{1 if viewer else 0}')")
        state.set_current(frame=start, playing=False)
        page = ctx.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(base + path)
        page.wait_for_function(ALL_SHOWN_JS, arg=start, timeout=TIMEOUT_MS)
        page.wait_for_function(SETTLED_JS, timeout=TIMEOUT_MS)
        has_toggle = page.locator("#viewer-toggle").count() > 0
        if viewer:
            page.frame_locator("#viewer").locator("canvas").first.wait_for(timeout=TIMEOUT_MS)
            page.wait_for_timeout(1500)
        elif not has_toggle:
            page.evaluate("document.getElementById('viewer-section').remove()")
        uncached = [
            page.evaluate(CLICK_JS, ["next", start + k, TIMEOUT_MS]) for k in range(1, n + 1)
        ]
        cached = [
            page.evaluate(CLICK_JS, ["prev", start + n - k, TIMEOUT_MS]) for k in range(1, n + 1)
        ]
        return {
            "frames_uncached": list(range(start + 1, start + n + 1)),
            "uncached_ms": _stats(uncached),
            "cached_ms": _stats(cached),
            "page_errors": errors[:3],
        }
    finally:
        ctx.close()


# per on-screen image: how many new frames it showed over the last ``span`` ms of playing
# (the page's own log, the one its "reached N fps" label reads)
PLAY_RATES_JS = """(span) => {
  const ui = window.flowviz.ui, now = performance.now();
  return Object.fromEntries(window.flowviz.frameImages().map((id) => [id,
    (ui.shownLog[id] || []).filter((x) => now - x.t <= span).length / (span / 1000)]));
}"""
PLAY_S = 10.0  # seconds of playing per rate; the rates are read over the last 8


def _play_run(browser, base: str, start: int, fps: float, state) -> dict:
    """Press Play at ``fps`` from frame ``start`` (frames not computed yet) with the viewer
    hidden; after :data:`PLAY_S` s, each on-screen image's rate of new frames over the last
    8 s, as the page counts them, and what its "reached" label says."""
    ctx = browser.new_context(viewport={"width": 1600, "height": 1250})
    try:
        ctx.add_init_script("localStorage.setItem('flowviz.viewer', '0')")
        state.set_current(frame=start, playing=False, fps=fps)
        page = ctx.new_page()
        page.goto(base + "/")
        page.wait_for_function(ALL_SHOWN_JS, arg=start, timeout=TIMEOUT_MS)
        page.wait_for_function(SETTLED_JS, timeout=TIMEOUT_MS)
        shown_before = state.current.frame
        page.click("#play")
        page.wait_for_timeout(int(1000 * PLAY_S))
        rates = page.evaluate(PLAY_RATES_JS, 8000)
        label = page.locator("#fps-reached").text_content()
        state.set_current(playing=False)
        frames = state.current.frame - shown_before
        return {
            "requested_fps": fps,
            "page_reached_fps": round(min(rates.values()), 2) if rates else None,
            "page_label": label,
            "per_image_fps": {k: round(v, 2) for k, v in sorted(rates.items())},
            "server_frames_per_s": round(frames / PLAY_S, 2),
        }
    finally:
        ctx.close()


def _ratio(a: dict | None, b: dict | None) -> float | None:
    if not a or not b or a.get("median") is None or not b.get("median"):
        return None
    return round(a["median"] / b["median"], 3)


def run_browser(
    *,
    seq: str = "09",
    frames: int = 4,
    reference_page: str | Path | None = None,
    play: bool = True,
) -> dict:
    """The figures of the module docstring as a dict (``skipped`` says why when it cannot run)."""
    if not CHROMIUM.exists():
        return {"skipped": f"no Chromium at {CHROMIUM} (apt-get install chromium): not measured"}
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return {"skipped": "Python Playwright is not installed: not measured"}
    from app.bootstrap import build_services
    from app.server import AppServer

    ref = None if reference_page is None else Path(reference_page)
    if ref is not None and not (ref / "index.html").is_file():
        raise ValueError(f"--reference-page {ref}: no index.html there")
    print("bench app (browser): opening the app in Chromium ...", file=sys.stderr)
    with contextlib.redirect_stdout(sys.stderr):  # viser's banner: stdout is the JSON's
        services = build_services(ServeConfig(seq=seq, prefetch_ahead=0))
        state = services.state
        config = dataclasses.replace(state.config, port=_free_port(), viser_port=_free_port())
        server = AppServer(services, config)
    if ref is not None:
        _mount_reference(server.app, ref)
    pages = [("page", "/")] + ([("reference", "/reference/")] if ref is not None else [])
    n_frames = len(state.sequence(seq))
    # interleaved (hidden: page, reference; shown: page, reference) so that the load of
    # this shared machine drifts over the pairs compared, not between them
    runs = [(name, path, viewer) for viewer in (False, True) for name, path in pages]
    need = 5 + len(runs) * (frames + 3)
    if n_frames < need:
        raise ValueError(f"sequence {seq} has {n_frames} frames; the browser runs need {need}")
    out: dict = {
        "chromium": str(CHROMIUM),
        "what": "ms from the click on next (prev) until the frame label and every on-screen "
        "grid and camera image show the new frame, measured in the page",
        "frames_per_run": frames,
        "prefetch_ahead": 0,
        "reference_page": None if ref is None else str(ref),
    }
    try:
        with contextlib.redirect_stdout(sys.stderr):
            server.start()
        base = server.urls[0].split("?")[0].rstrip("/")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
            try:
                for k, (name, path, viewer) in enumerate(runs):
                    start = 5 + k * (frames + 3)
                    key = "viewer_shown" if viewer else "viewer_hidden"
                    print(f"bench app (browser): {name}, {key}, frames {start}.. ", file=sys.stderr)
                    out.setdefault(name, {})[key] = _one_run(
                        browser, base, path, start, frames, viewer, state
                    )
                if play:
                    # playing computes ahead as `flowviz serve` does (the clicks above ran
                    # without it, so that they found nothing ready)
                    state.config = dataclasses.replace(state.config, prefetch_ahead=PREFETCH)
                    start = n_frames // 2
                    for fps in (5.0, 10.0):
                        print(f"bench app (browser): playing at {fps:g} fps", file=sys.stderr)
                        out.setdefault("playback", {})[f"fps_{fps:g}"] = _play_run(
                            browser, base, start, fps, state
                        )
                        start += int(PLAY_S * fps) + 20  # again from frames not computed
            finally:
                browser.close()
    finally:
        with contextlib.redirect_stdout(sys.stderr):
            server.stop()  # and the services
    if ref is not None:
        out["ratio_page_over_reference"] = {
            key: {
                kind: _ratio(out["page"][key][f"{kind}_ms"], out["reference"][key][f"{kind}_ms"])
                for kind in ("uncached", "cached")
            }
            for key in ("viewer_hidden", "viewer_shown")
        }
    return out
