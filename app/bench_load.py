"""``flowviz bench load [--clients 8] [--requests 200] [--json]``: the server under load.

The app is started in-process on loopback (uvicorn for the REST API, viser for the 3D
viewer, as ``flowviz serve`` does) on the synthetic twin 09 with the shipped checkpoint
(untrained weights, flagged, where none is shipped). Then, all at once:

* ``clients`` websocket clients connect to the viser port with viser's own subprotocol
  and keep reading every message it sends them (the scene and GUI updates that the
  REST ``PUT /api/current`` requests below trigger, for every client);
* a finetune job is started through ``POST /api/finetune``;
* ``requests`` REST requests go out over a pool of ``workers`` threads, spread over the
  API: pair results (with their metrics), view PNGs, boxes, the sequence, the
  trajectory, moving the current frame, the job's progress, health.

It reports the errors (any response other than 200/202/304, a transport error or
timeout, a websocket client that lost its connection or read nothing, a failed job),
latency percentiles overall and per endpoint, how the process's resident memory grew
(sampled every 20 ms from /proc; also after ``gc`` and glibc's ``malloc_trim``, which
tells live memory from freed memory the allocator keeps), the result cache against its
limits (:class:`app.config.CacheLimits`: 48 entries / 768 MB by default), and the job's
final state. The same requests then run a second time on the finetuned model: memory that
kept growing there would be a leak rather than a working set. ``small=True`` serves a
9.6 m grid with a quarter-width network instead, so that a test runs it in seconds.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import random
import re
import socket
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, wait

import httpx

from app.bootstrap import build_services
from app.config import ServeConfig
from app.model_store import ModelOrigin
from app.server import AppServer
from flowcore.errors import FlowvizError

OK_STATUSES = (200, 202, 304)
REQUEST_TIMEOUT_S = 120.0
VIEWS = ("scene_flow", "motion_flow", "motion_mask", "max_height", "gt_flow")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rss_mb() -> float:
    """Resident set size of this process now, MiB (Linux /proc; 0 where unavailable)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _rss_after_trim() -> float | None:
    """RSS once garbage is collected and glibc has returned its free pages to the OS.

    Freed tensors and arrays stay in glibc's per-thread arenas (a finetune step frees
    ~1 GB): RSS alone overstates what is still alive. None off glibc.
    """
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        return None
    return _rss_mb()


class _RssSampler(threading.Thread):
    def __init__(self, period_s: float = 0.02):
        super().__init__(name="bench-load-rss", daemon=True)
        self.period_s = period_s
        self.peak_mb = _rss_mb()
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.wait(self.period_s):
            self.peak_mb = max(self.peak_mb, _rss_mb())

    def stop(self) -> float:
        self._stop_event.set()
        self.join()
        return max(self.peak_mb, _rss_mb())


class _ViewerClient(threading.Thread):
    """One websocket connection to viser that reads everything it is sent."""

    def __init__(self, url: str, index: int):
        super().__init__(name=f"bench-load-ws-{index}", daemon=True)
        self.url = url
        self.messages = 0
        self.bytes = 0
        self.error: str | None = None
        self.connected = threading.Event()
        self.first_message = threading.Event()
        self._stop_event = threading.Event()

    def run(self) -> None:
        import viser
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        try:
            with connect(
                self.url,
                subprotocols=[f"viser-v{viser.__version__}"],
                max_size=None,  # scene messages carry point clouds of ~1 MB
                open_timeout=30,
                close_timeout=2,
            ) as ws:
                self.connected.set()
                while not self._stop_event.is_set():
                    try:
                        msg = ws.recv(timeout=0.1)
                    except TimeoutError:
                        continue
                    self.messages += 1
                    self.bytes += len(msg)
                    self.first_message.set()
        except ConnectionClosed as exc:
            if not self._stop_event.is_set():
                self.error = f"connection closed by the server: {exc}"
        except Exception as exc:  # noqa: BLE001 (reported, never raised: a benchmark figure)
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.connected.set()
            self.first_message.set()

    def stop(self) -> None:
        self._stop_event.set()


def _request_plan(
    n: int, seq: str, n_frames: int, seed: int
) -> list[tuple[str, str, str, dict | None]]:
    """(endpoint name, method, url, json body) for ``n`` requests, seeded."""
    rng = random.Random(seed)
    frames = list(range(1, n_frames))  # frame 0 has no pair
    plan = []
    for _ in range(n):
        i = rng.choice(frames)
        plan.append(
            rng.choice(
                [
                    ("result", "GET", f"/api/sequences/{seq}/frames/{i}/result", None),
                    ("result", "GET", f"/api/sequences/{seq}/frames/{i}/result", None),
                    (
                        "view_png",
                        "GET",
                        f"/api/sequences/{seq}/frames/{i}/views/{rng.choice(VIEWS)}.png",
                        None,
                    ),
                    (
                        "view_png",
                        "GET",
                        f"/api/sequences/{seq}/frames/{i}/views/{rng.choice(VIEWS)}.png",
                        None,
                    ),
                    ("boxes", "GET", f"/api/sequences/{seq}/frames/{i}/boxes", None),
                    ("sequence", "GET", f"/api/sequences/{seq}", None),
                    ("trajectory", "GET", f"/api/sequences/{seq}/trajectory", None),
                    ("set_current", "PUT", "/api/current", {"frame": i}),
                    ("job", "GET", "/api/jobs/{job}", None),
                    ("health", "GET", "/api/health", None),
                ]
            )
        )
    return plan


def _percentiles(ms: list[float]) -> dict[str, float | None]:
    if not ms:
        return {"p50": None, "p95": None, "max": None}
    s = sorted(ms)
    p95 = s[min(len(s) - 1, max(0, round(0.95 * len(s)) - 1))]
    return {
        "p50": round(statistics.median(s), 1),
        "p95": round(p95, 1),
        "max": round(s[-1], 1),
    }


def _make_state(config: ServeConfig, *, small: bool):
    if not small:
        return build_services(config)
    from flowcore.grid.spec import GridSpec
    from flowcore.model import ModelConfig
    from flowcore.pipeline import FlowPipeline

    pipeline = FlowPipeline.untrained(
        ModelConfig(width_mult=0.25), spec=GridSpec(extent_m=9.6, cell_m=0.15), seed=0
    )
    return build_services(config, pipeline=pipeline, origin=ModelOrigin(None, untrained=True))


def run(
    *,
    clients: int = 8,
    requests: int = 200,
    workers: int = 16,
    finetune_steps: int = 5,
    frames: int = 9,
    seq: str = "09",
    small: bool = False,
    seed: int = 0,
    deadline_s: float = 600.0,
) -> dict:
    """Run the load and return its figures (see the module docstring).

    Args:
        clients: viser websocket clients held open throughout.
        requests: REST requests, issued ``workers`` at a time.
        finetune_steps: optimiser steps of the finetune job running meanwhile (1..50).
        frames: requests touch frames 1..frames-1 (the pairs that get computed and cached).
        small: a small grid and network instead of the served one (tests).
        deadline_s: give up (and report a deadlock) when the requests have not all
            finished by then.
    """
    if clients < 0 or requests < 1 or workers < 1 or frames < 2:
        raise FlowvizError(
            f"bench load: need clients >= 0, requests >= 1, workers >= 1, frames >= 2; "
            f"got {clients}, {requests}, {workers}, {frames}"
        )
    # viser prints its banner on stdout, where --json promises exactly one JSON object
    with contextlib.redirect_stdout(sys.stderr):
        return _run(
            clients, requests, workers, finetune_steps, frames, seq, small, seed, deadline_s
        )


class _Round:
    """Latencies, statuses and failures of one batch of requests."""

    def __init__(self) -> None:
        self.latencies: dict[str, list[float]] = {}
        self.statuses: dict[str, int] = {}
        self.failures: list[str] = []
        self.seconds = 0.0
        self.unfinished = 0
        self._lock = threading.Lock()

    def fire(
        self, http: httpx.Client, plan, *, job_id: str | None, workers: int, deadline_s: float
    ):
        def one(item) -> None:
            name, method, url, body = item
            url = url.replace("{job}", job_id or "ft-0")
            t = time.perf_counter()
            try:
                resp = http.request(method, url, json=body)
                status = str(resp.status_code)
                bad = resp.status_code not in OK_STATUSES
                detail = f"{method} {url} -> {resp.status_code} {resp.text[:200]}"
            except httpx.HTTPError as exc:
                status, bad, detail = type(exc).__name__, True, f"{method} {url}: {exc!r}"
            ms = 1000.0 * (time.perf_counter() - t)
            with self._lock:
                self.latencies.setdefault(name, []).append(ms)
                self.statuses[status] = self.statuses.get(status, 0) + 1
                if bad:
                    self.failures.append(detail)

        t0 = time.perf_counter()
        pool = ThreadPoolExecutor(workers, thread_name_prefix="bench-load-http")
        futures = [pool.submit(one, item) for item in plan]
        _, not_done = wait(futures, timeout=deadline_s)
        # a deadlocked request must not hang the benchmark too: report it and move on
        pool.shutdown(wait=not not_done, cancel_futures=True)
        self.seconds = time.perf_counter() - t0
        self.unfinished = len(not_done)
        if not_done:
            self.failures.append(f"{len(not_done)} requests unfinished after {deadline_s} s")
        return self

    def all_ms(self) -> list[float]:
        return [v for vs in self.latencies.values() for v in vs]

    def summary(self) -> dict:
        ms = self.all_ms()
        return {
            "errors": len(self.failures),
            "status_counts": dict(sorted(self.statuses.items())),
            "latency_ms": _percentiles(ms),
            "seconds": round(self.seconds, 2),
            "requests_per_s": round(len(ms) / self.seconds, 2) if self.seconds > 0 else None,
        }


def _run(clients, requests, workers, finetune_steps, frames, seq, small, seed, deadline_s) -> dict:
    t_setup = time.perf_counter()
    print(f"bench load: opening twin {seq} and the model ...", file=sys.stderr)
    config = ServeConfig(seq=seq, host="127.0.0.1", port=_free_port(), viser_port=_free_port())
    services = _make_state(config, small=small)
    state = services.state
    n_frames = min(frames, len(state.sequence(seq)))
    server = AppServer(services, config)
    ws_clients: list[_ViewerClient] = []
    sampler: _RssSampler | None = None
    try:
        server.start()
        base, viewer_url = (u.rstrip("/") for u in server.urls)
        ws_url = re.sub(r"^http", "ws", viewer_url)
        ws_clients = [_ViewerClient(ws_url, k) for k in range(clients)]
        for c in ws_clients:
            c.start()
        for c in ws_clients:
            c.first_message.wait(30)
        setup_s = time.perf_counter() - t_setup

        info = state.model_info()
        limits = state.cache_stats()
        rss_before = _rss_mb()
        sampler = _RssSampler()
        sampler.start()
        plan = _request_plan(requests, seq, n_frames, seed)
        failures: list[str] = []
        job = None
        with httpx.Client(base_url=base, timeout=REQUEST_TIMEOUT_S) as http:
            t0 = time.perf_counter()
            r = http.post("/api/finetune", json={"seq": seq, "frame": 2, "steps": finetune_steps})
            job_id = r.json()["id"] if r.status_code == 202 else None
            if job_id is None:
                failures.append(f"POST /api/finetune -> {r.status_code} {r.text[:200]}")
            print(
                f"bench load: {requests} requests during finetune job {job_id} ...", file=sys.stderr
            )
            during = _Round().fire(
                http, plan, job_id=job_id, workers=workers, deadline_s=deadline_s
            )
            job_running_after_requests = (
                job_id is not None and http.get(f"/api/jobs/{job_id}").json()["state"] == "running"
            )
            if job_id is not None:
                end = time.monotonic() + deadline_s
                while time.monotonic() < end:
                    job = http.get(f"/api/jobs/{job_id}").json()
                    if job["state"] in ("done", "failed", "discarded"):
                        break
                    time.sleep(0.1)
            job_s = time.perf_counter() - t0
            rss_after_1 = _rss_mb()
            # the same requests again on the finetuned model (new pairs, cache filling up):
            # memory that kept growing here would be a leak rather than a working set
            print("bench load: the same requests again after the job ...", file=sys.stderr)
            after = _Round().fire(http, plan, job_id=job_id, workers=workers, deadline_s=deadline_s)
        time.sleep(0.3)  # let the clients read the last redraws
        rss_peak = sampler.stop()
        sampler = None
        rss_after_2 = _rss_mb()
        rss_live = _rss_after_trim()
        cache = state.cache_stats()
        for c in ws_clients:
            c.stop()
        for c in ws_clients:
            c.join(10)
        ws_errors = [f"viewer client {k}: {c.error}" for k, c in enumerate(ws_clients) if c.error]
        ws_errors += [
            f"viewer client {k}: received nothing"
            for k, c in enumerate(ws_clients)
            if not c.error and c.messages == 0
        ]
        job_state = None if job is None else job["state"]
        if job is not None and job_state not in ("done", "discarded"):
            failures.append(f"finetune job {job_id} ended {job_state}: {job.get('error')}")
        problems = failures + during.failures + after.failures + ws_errors
        merged: dict[str, list[float]] = {}
        for rnd in (during, after):
            for k, v in rnd.latencies.items():
                merged.setdefault(k, []).extend(v)
        return {
            "bench": "load",
            "sequence": seq,
            "small": small,
            "untrained": info.untrained,
            "model_parameters": info.parameters,
            "grid_cells": state.pipeline().spec.size,
            "clients": clients,
            "requests": requests,
            "workers": workers,
            "frames": [1, n_frames - 1],
            "errors": len(problems),
            "error_examples": problems[:5],
            "deadlock": bool(during.unfinished or after.unfinished),
            "during_finetune": {
                **during.summary(),
                "job_still_running_when_they_finished": job_running_after_requests,
            },
            "after_finetune": after.summary(),
            "latency_ms_by_endpoint": {
                k: {"n": len(v), **_percentiles(v)} for k, v in sorted(merged.items())
            },
            "viewer_clients": {
                "connected": sum(c.messages > 0 for c in ws_clients),
                "errors": len(ws_errors),
                "messages": sum(c.messages for c in ws_clients),
                "mb_received": round(sum(c.bytes for c in ws_clients) / 2**20, 1),
            },
            "rss_mb": {
                "before": round(rss_before, 1),
                "peak": round(rss_peak, 1),
                "after_finetune": round(rss_after_1, 1),
                "after_second_round": round(rss_after_2, 1),
                "after_gc_and_malloc_trim": None if rss_live is None else round(rss_live, 1),
                "growth_peak": round(rss_peak - rss_before, 1),
                "growth_second_round": round(rss_after_2 - rss_after_1, 1),
            },
            "cache": {
                "entries": cache.entries,
                "max_entries": limits.max_entries,
                "mb": round(cache.bytes / 2**20, 1),
                "max_mb": round(limits.max_bytes / 2**20, 1),
                "hits": cache.hits,
                "misses": cache.misses,
                "evictions": cache.evictions,
            },
            "finetune": None
            if job is None
            else {
                "id": job["id"],
                "state": job_state,
                "steps_done": job["steps_done"],
                "steps": job["steps"],
                "seconds": round(job_s, 2),
                "rolled_back": job.get("rolled_back"),
                "error": job.get("error"),
                "model_version_after": job.get("model_version_after"),
            },
            "total_s": round(time.perf_counter() - t_setup, 2),
            "setup_s": round(setup_s, 2),
        }
    finally:
        if sampler is not None:
            sampler.stop()
        for c in ws_clients:
            c.stop()
        server.stop()
