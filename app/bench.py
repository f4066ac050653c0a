"""``flowviz bench app --json``: how long switching frames takes on the server.

For the shipped checkpoint on twin 09 (untrained weights, flagged, where no checkpoint is
shipped), medians over frames never computed before and over cached ones, against the
targets of issue 19 (150 ms uncached, 20 ms cached, a 2-core AVX2 CPU in fp32):

- ``switch_uncached_first_image_ms``: set the frame -> the pair's flow -> its scene-flow
  PNG (what the page shows first; the analysis is not waited for);
- ``switch_uncached_ms``: the same -> the analysis (losses, masks, fit, boxes) -> the 3D
  viewer's scene and panel redrawn;
- ``switch_cached_ms``: the same for a cached frame;

with where the time goes (the pipeline's stage timings: grid, inference, analysis; frame
loading; PNG; the viewer's redraw), the network runtime and precision that served, the
flow of the same pairs on PyTorch eager fp32 (the previous shipped call) beside it with
the ratio, what the page's PNGs cost the first time, and playback: frames shown per second
at 5 and 10 fps requested.

Then, in Chromium (:mod:`app.bench_browser`, skipped with a note where Chromium is absent):
the switch times a person feels, "click next until every image shows", uncached and
cached, with the embedded viewer shown and hidden, under ``browser``; with
``reference_page`` (``--reference-page DIR``, e.g. the main branch's ``static/``) the same
runs on that version of the page, served by the same server, and the ratios.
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

TARGET_UNCACHED_MS = 150.0  # issue 19, 2-core AVX2 CPU, fp32
TARGET_CACHED_MS = 20.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _median(xs: list[float]) -> float:
    return round(statistics.median(xs), 2) if xs else float("nan")


def run(
    *,
    repeats: int = 7,
    seq: str = "09",
    with_viewer: bool = True,
    playback_s: float = 6.0,
    browser: bool = True,
    browser_frames: int = 4,
    reference_page: str | None = None,
) -> dict:
    out = _run_server(repeats=repeats, seq=seq, with_viewer=with_viewer, playback_s=playback_s)
    if browser:
        from app.bench_browser import run_browser

        out["browser"] = run_browser(seq=seq, frames=browser_frames, reference_page=reference_page)
    else:
        out["browser"] = {"skipped": "--no-browser: not measured"}
    return out


def _run_server(*, repeats: int, seq: str, with_viewer: bool, playback_s: float) -> dict:
    t0 = time.perf_counter()
    print(f"bench app: opening twin {seq} and the model ...", file=sys.stderr)
    services = build_services(ServeConfig(seq=seq, prefetch_ahead=3))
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
        state.analysed(state.pair(seq, warm))  # warm-up: first-call allocations, thread pools
        state.view_png(seq, warm, "scene_flow")
        if viewer is not None:
            viewer.redraw()

        def switch(i: int) -> dict:
            """What moving the frame costs the server, ms: to the page's first image (the
            flow and its scene-flow PNG), to the analysis, to the viewer's redraw."""
            t = time.perf_counter()
            state.set_current(frame=i)
            entry = state.pair(seq, i)
            t_flow = time.perf_counter()
            state.view_png(seq, i, "scene_flow")
            t_image = time.perf_counter()
            result = state.analysed(entry)
            t_analysis = time.perf_counter()
            if viewer is not None:
                viewer.redraw()
            t_end = time.perf_counter()
            return {
                "flow": 1000.0 * (t_flow - t),
                "first_image": 1000.0 * (t_image - t),
                "analysed": 1000.0 * (t_analysis - t),
                "total": 1000.0 * (t_end - t),
                "stages": result.timings_ms,
            }

        # a jump to a frame never computed, then one step forward from it (Next): the
        # step finds frame i's grid and its encoder features from the jump's pair
        first, steps = [], []
        for i in timed:
            first.append(switch(i))
            if i + 1 < n:
                steps.append(switch(i + 1))
        again = [switch(i) for _ in range(3) for i in timed]
        pngs = []
        for i in timed:
            entry = state.pair(seq, i)
            t = time.perf_counter()
            for v in available_views(entry.result):
                state.view_png(seq, i, v)
            pngs.append(1000.0 * (time.perf_counter() - t))
        reference = _reference_flow_ms(state, seq, timed)
        playback = _playback(state, seq, n, duration_s=playback_s) if playback_s > 0 else None
        info = state.model_info()
        stages = [s["stages"] for s in first]
        profile = {
            k: _median([s[k] for s in stages if k in s])
            for k in ("grid", "inference", "inference_backward", "analysis", "total")
        }
        med = {
            k: _median([s[k] for s in first]) for k in ("flow", "first_image", "analysed", "total")
        }
        cached = {
            k: _median([s[k] for s in again]) for k in ("flow", "first_image", "analysed", "total")
        }
        step = {
            k: _median([s[k] for s in steps]) for k in ("flow", "first_image", "analysed", "total")
        }
        step_stages = [s["stages"] for s in steps]
        uncached_ms, cached_ms = med["total"], cached["total"]
        pipeline = state.pipeline()
        return {
            "bench": "app",
            "sequence": seq,
            "frames_timed": timed,
            "repeats": len(timed),
            "checkpoint": info.checkpoint_path,
            "untrained": info.untrained,
            "model_parameters": info.parameters,
            "grid_cells": pipeline.spec.size,
            "tile_cells": pipeline.tile_cells,
            "runtime": info.runtime,
            "precision": info.precision,
            "runtime_fallback": info.runtime_fallback,
            "bf16_autocast": pipeline.bf16_autocast,
            "bf16": info.precision == "bf16",
            "includes_viewer_redraw": viewer is not None,
            # the page's first image: set the frame, the pair's flow, its scene-flow PNG
            # (the analysis is not waited for)
            "switch_uncached_first_image_ms": med["first_image"],
            # everything: + the analysis (losses, masks, fit) + the 3D viewer's redraw
            "switch_uncached_ms": uncached_ms,
            # one frame forward from a computed one (Next, or playing), never computed
            "step_uncached_first_image_ms": step["first_image"],
            "step_uncached_ms": step["total"],
            "profile_step_uncached_ms": {
                k: _median([s[k] for s in step_stages if k in s])
                for k in ("grid", "inference", "inference_backward", "analysis")
            },
            "switch_cached_ms": cached_ms,
            "reference": {
                "name": "issue 19 targets",
                "uncached_ms": TARGET_UNCACHED_MS,
                "cached_ms": TARGET_CACHED_MS,
            },
            "ratio_uncached_first_image": round(med["first_image"] / TARGET_UNCACHED_MS, 3),
            "ratio_uncached": round(uncached_ms / TARGET_UNCACHED_MS, 3),
            "ratio_cached": round(cached_ms / TARGET_CACHED_MS, 3),
            "reference_runtime_flow": reference,
            "profile_uncached_ms": {
                **profile,
                "frame_load_and_bookkeeping": round(
                    med["flow"] - profile["grid"] - profile["inference"], 2
                ),
                "scene_flow_png": round(med["first_image"] - med["flow"], 2),
                "analysis_wait": round(med["analysed"] - med["first_image"], 2),
                "viewer_redraw": round(med["total"] - med["analysed"], 2),
            },
            "profile_cached_ms": {
                "state_lookup": cached["flow"],
                "scene_flow_png": round(cached["first_image"] - cached["flow"], 2),
                "viewer_redraw": round(cached["total"] - cached["analysed"], 2),
            },
            "page_all_view_pngs_first_render_ms": _median(pngs),
            "playback": playback,
            "setup_s": round(setup_s, 2),
        }
    finally:
        if viewer is not None:
            viewer.close()
        if server is not None:
            with contextlib.redirect_stdout(sys.stderr):  # its "Server stopped" line too
                server.stop()
        services.close()


def _reference_flow_ms(state, seq: str, frames: list[int]) -> dict:
    """The flow of the same pairs (grids made beforehand) on the served runtime and on
    PyTorch eager fp32 with the previous shipped call (both directions as a batch of two
    through the encoder, on the previous shipped tiles,
    :data:`flowcore.bench.runtimes.PREVIOUS_TILE_CELLS`, whatever the checkpoint's own
    tile) and the previous shipped network
    (:func:`flowcore.bench.runtimes.reference_network`: the width-0.5 network shipped until
    2026-12-24 at the +-20 correlation window, where the package ships it), interleaved:
    the ratio of the network, runtime, tile and staging choices."""
    import torch

    from flowcore.bench.runtimes import PREVIOUS_TILE_CELLS, reference_network
    from flowcore.losses import upsample_flow
    from flowcore.model.staged import GridEncodings, StagedPair
    from flowcore.model.tiling import tiled_flow

    pipeline = state.pipeline()
    model = pipeline.model
    reference = reference_network(
        model, pipeline.model_config, serves_default=not state.model_info().untrained
    )
    previous_model = reference.network
    pairs = []
    for i in frames:
        g1 = pipeline.grids(state.frame(seq, i - 1))
        g2 = pipeline.grids(state.frame(seq, i))
        pairs.append((pipeline.tensors(g1)[0], pipeline.tensors(g2)[0]))

    def previous(a, b):
        def flow_fn(x, y):
            with torch.inference_mode():
                return upsample_flow(previous_model(x, y)[0].float(), x.shape[-2:])

        return tiled_flow(
            flow_fn, a, b, tile=PREVIOUS_TILE_CELLS, overlap=pipeline.tile_overlap_cells
        )

    class _Grid:  # a key for the encodings (the app keys them on its GridMap objects)
        pass

    def forward_first(a, b, *, grid_1_encoded: bool) -> float:
        """ms to the forward flow alone, as the app's first image gets it (the backward
        direction is deferred to the analysis)."""
        g1, g2 = _Grid(), _Grid()
        stage = {
            "tile": pipeline.tile_cells,
            "overlap": pipeline.tile_overlap_cells,
            "bf16": pipeline.bf16_autocast,
            "encodings": GridEncodings(),  # fresh: nothing kept from another pair
        }
        if grid_1_encoded:  # stepping forward: frame i was the previous pair's frame 2
            StagedPair(model, b, a, grid_1=_Grid(), grid_2=g1, **stage)
        t = time.perf_counter()
        StagedPair(model, a, b, grid_1=g1, grid_2=g2, **stage).forward()
        return 1000.0 * (time.perf_counter() - t)

    served, ref, jump, step = [], [], [], []
    for a, b in pairs:
        t = time.perf_counter()
        pipeline.infer(a, b)
        served.append(1000.0 * (time.perf_counter() - t))
        t = time.perf_counter()
        previous(a, b)
        ref.append(1000.0 * (time.perf_counter() - t))
        if pipeline.staged():
            jump.append(forward_first(a, b, grid_1_encoded=False))
            step.append(forward_first(a, b, grid_1_encoded=True))
    out = {
        "name": (
            "PyTorch eager fp32, model(cat(a, b), cat(b, a)) on the previous tiles, the "
            f"previous network: {reference.name}"
        ),
        "reference_network": reference.name,
        "reference_width_mult": reference.config.width_mult,
        "reference_max_displacement": reference.config.max_displacement,
        "reference_tile_cells": PREVIOUS_TILE_CELLS,
        "served_tile_cells": pipeline.tile_cells,
        "served_ms": _median(served),
        "reference_ms": _median(ref),
        "ratio_reference_over_served": round(_median(ref) / _median(served), 2),
    }
    if jump:
        out.update(
            {
                # the first image's network time: both grids encoded, the forward direction
                "served_forward_first_jump_ms": _median(jump),
                "ratio_reference_over_forward_first_jump": round(_median(ref) / _median(jump), 2),
                # stepping forward: frame 1's encoder features kept from the previous pair
                "served_forward_first_step_ms": _median(step),
                "ratio_reference_over_forward_first_step": round(_median(ref) / _median(step), 2),
            }
        )
    return out


def _playback(state, seq: str, n: int, *, duration_s: float) -> dict:
    """Press Play at 5 and at 10 fps from a frame not computed yet; the frames shown per
    second (the player shows a frame only once its pair is computed; the 3D viewer's
    redraw, in its own thread in the app, is not part of this)."""
    out = {}
    start = 1 + n // 3
    for fps in (5.0, 10.0):
        shown: list[float] = []

        def on_event(event, shown=shown) -> None:
            if event.kind == "current" and event.current.playing:
                shown.append(time.perf_counter())

        unsubscribe = state.subscribe(on_event)
        state.set_current(frame=start, playing=True, fps=fps)
        time.sleep(duration_s)
        state.set_current(playing=False)
        unsubscribe()
        frames = max(len(shown) - 1, 0)  # the first event is the Play itself
        # the rate between the first and the last frame shown (not frames / duration_s,
        # which counts a frame due at the very end of the window or not, by a race)
        span_s = shown[-1] - shown[1] if frames >= 2 else 0.0
        out[f"fps_{fps:g}"] = {
            "requested_fps": fps,
            "reached_fps": round((frames - 1) / span_s, 2) if span_s > 0 else 0.0,
            "frames_shown": frames,
            "seconds": duration_s,
        }
        start = min(n - 1, start + frames + 10 * int(fps))  # again from frames not computed
    return out
