"""Many requests at once while a finetune job runs and the player plays: no 5xx, no deadlock."""

from __future__ import annotations

import dataclasses
import random
import socket
import time
from concurrent.futures import ThreadPoolExecutor

import httpx

from app.jobs import FinetuneSettings
from app.server import AppServer


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_200_parallel_requests_during_a_finetune_job(services, state):
    config = dataclasses.replace(state.config, port=free_port(), viser_port=free_port())
    server = AppServer(services, config)
    server.start()
    base = server.urls[0].rstrip("/")
    rng = random.Random(0)
    urls = []
    for _ in range(200):
        i = rng.randrange(0, 6)
        urls.append(
            rng.choice(
                [
                    ("GET", f"/api/sequences/09/frames/{i}/result", None),
                    ("GET", f"/api/sequences/09/frames/{i}/views/scene_flow.png", None),
                    ("GET", f"/api/sequences/09/frames/{i}/boxes", None),
                    ("GET", "/api/sequences/09/trajectory", None),
                    ("PUT", "/api/current", {"frame": i}),
                    ("PUT", "/api/loss-weights", {"w_spatial": rng.choice([1.0, 2.0])}),
                    ("GET", "/api/health", None),
                ]
            )
        )
    try:
        job = services.finetune.start(frame=2, settings=FinetuneSettings(steps=10))
        state.set_current(playing=True, fps=30.0)
        t0 = time.monotonic()
        with httpx.Client(base_url=base, timeout=120) as client, ThreadPoolExecutor(16) as pool:
            statuses = list(
                pool.map(lambda u: client.request(u[0], u[1], json=u[2]).status_code, urls)
            )
        elapsed = time.monotonic() - t0
        state.set_current(playing=False)
        deadline = time.monotonic() + 120
        while not state.job(job.id).finished and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        server.stop()
    assert all(s < 500 for s in statuses), sorted(set(statuses))
    assert state.job(job.id).state in ("done", "discarded")
    stats = state.cache_stats()
    assert stats.entries <= stats.max_entries and stats.bytes <= stats.max_bytes
    assert elapsed < 120
