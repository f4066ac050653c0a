"""``flowviz bench app --json``: how long switching frames takes on the server.

For the shipped checkpoint on twin 09 (untrained weights, flagged, where no checkpoint is
shipped): the median time from "set the current frame" to "the pair result is ready and the
3D viewer's scene and panel are redrawn" for frames never computed before (inference
included) and for cached ones, against the targets of the app issue (300 ms and 30 ms on
this CPU), with where the time goes (the pipeline's own stage timings: grid, inference,
analysis; loading the two scans; the viewer's redraw), and what the page's PNGs cost the
first time they are asked for (they are cached with the result after that).
"""

from __future__ import annotations

import contextlib
import socket
import statistics
import sys
import time

from app.bootstrap import build_services
from app.config import ServeConfig
from app.views import available_views

TARGET_UNCACHED_MS = 300.0
TARGET_CACHED_MS = 30.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _median(xs: list[float]) -> float:
    return round(statistics.median(xs), 2) if xs else float("nan")


def run(*, repeats: int = 7, seq: str = "09", with_viewer: bool = True) -> dict:
    t0 = time.perf_counter()
    print(f"bench app: opening twin {seq} and the model ...", file=sys.stderr)
    services = build_services(ServeConfig(seq=seq, prefetch_ahead=0))
    state = services.state
    setup_s = time.perf_counter() - t0
    n = len(state.sequence(seq))
    if n < 3:
        raise ValueError(f"sequence {seq} has {n} frames; the benchmark needs at least 3")
    frames = [1 + (k * (n - 2)) // max(repeats, 1) for k in range(repeats + 1)]
    frames = list(dict.fromkeys(f for f in frames if 1 <= f < n))
    warm, timed = frames[0], frames[1:] or frames
    viewer = server = None
    try:
        if with_viewer:
            import viser

            from app.viewer.viewer import Viewer

            # viser prints its banner on stdout, where --json promises one JSON object
            with contextlib.redirect_stdout(sys.stderr):
                server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
            viewer = Viewer(services, server, start_thread=False)
        state.set_current(frame=warm)
        state.pair(seq, warm)  # warm-up: first-call allocations, thread pools
        if viewer is not None:
            viewer.redraw()

        def switch(i: int) -> tuple[float, float, dict]:
            """(total ms, state-only ms, stage timings): what moving the frame costs the server."""
            t = time.perf_counter()
            state.set_current(frame=i)
            entry = state.pair(seq, i)
            t_state = time.perf_counter()
            if viewer is not None:
                viewer.redraw()
            t_end = time.perf_counter()
            return 1000.0 * (t_end - t), 1000.0 * (t_state - t), entry.result.timings_ms

        first = [switch(i) for i in timed]
        again = [switch(i) for _ in range(3) for i in timed]
        pngs = []
        for i in timed:
            entry = state.pair(seq, i)
            t = time.perf_counter()
            for v in available_views(entry.result):
                state.view_png(seq, i, v)
            pngs.append(1000.0 * (time.perf_counter() - t))
        info = state.model_info()
        stages = [s for _, _, s in first]
        profile = {
            k: _median([s[k] for s in stages if k in s])
            for k in ("grid", "inference", "analysis", "total")
        }
        uncached_ms, cached_ms = (
            _median([a for a, _, _ in first]),
            _median([a for a, _, _ in again]),
        )
        uncached_state = _median([b for _, b, _ in first])
        return {
            "bench": "app",
            "sequence": seq,
            "frames_timed": timed,
            "repeats": len(timed),
            "checkpoint": info.checkpoint_path,
            "untrained": info.untrained,
            "model_parameters": info.parameters,
            "grid_cells": state.pipeline().spec.size,
            "tile_cells": state.pipeline().tile_cells,
            "bf16_autocast": state.pipeline().bf16_autocast,
            "bf16": state.pipeline().bf16_autocast,
            "includes_viewer_redraw": viewer is not None,
            "switch_uncached_ms": uncached_ms,
            "switch_cached_ms": cached_ms,
            "reference": {
                "name": "app issue targets",
                "uncached_ms": TARGET_UNCACHED_MS,
                "cached_ms": TARGET_CACHED_MS,
            },
            "ratio_uncached": round(uncached_ms / TARGET_UNCACHED_MS, 3),
            "ratio_cached": round(cached_ms / TARGET_CACHED_MS, 3),
            "profile_uncached_ms": {
                **profile,
                "frame_load_and_bookkeeping": round(uncached_state - profile["total"], 2),
                "viewer_redraw": round(uncached_ms - uncached_state, 2),
            },
            "profile_cached_ms": {
                "state_lookup": _median([b for _, b, _ in again]),
                "viewer_redraw": round(cached_ms - _median([b for _, b, _ in again]), 2),
            },
            "page_all_view_pngs_first_render_ms": _median(pngs),
            "setup_s": round(setup_s, 2),
        }
    finally:
        if viewer is not None:
            viewer.close()
        if server is not None:
            with contextlib.redirect_stdout(sys.stderr):  # its "Server stopped" line too
                server.stop()
        services.close()
