"""Latency of ``GET /api/health`` while ~40 clients ask for long work (issue 18).

Starts the app in-process on loopback (uvicorn, as ``flowviz serve`` does) on the test
fixtures' small street (``tests/app/appfixtures.py``: a small grid and network, so a pair
takes tens of milliseconds to a second on a shared CPU), then runs ``--clients`` threads
that each repeat ``GET /api/sequences/09/trajectory?compute_to=LAST`` (after a weight
change, so every pair is new) while one probe thread times ``/api/health`` every 50 ms.
Prints one JSON line: clients, requests, the probe count and health p50/p99/max in ms.

It talks HTTP only, so it measures an older checkout too (run it from that checkout's
root with this file copied in). A measurement, not a test: it asserts nothing about time.

    OMP_NUM_THREADS=1 python examples/health_under_load.py --clients 40 --seconds 20
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "app"))
from appfixtures import make_state  # noqa: E402

from app.server import AppServer  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=40)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--frames", type=int, default=400, help="enough that the work lasts")
    args = ap.parse_args()
    state = make_state(
        n=args.frames,
        save_dir=Path(tempfile.mkdtemp()),
        port=_free_port(),
        viser_port=_free_port(),
    )
    server = AppServer(state, state.config)
    server.start()
    base = f"http://127.0.0.1:{state.config.port}"
    stop = threading.Event()
    counts = {"requests": 0, "errors": 0}
    lock = threading.Lock()
    try:
        httpx.put(f"{base}/api/loss-weights", json={"w_data": 0.5}, timeout=30)  # new pairs
        url = f"{base}/api/sequences/09/trajectory?compute_to={args.frames - 1}"

        def client() -> None:
            with httpx.Client(timeout=600) as c:
                while not stop.is_set():
                    try:
                        ok = c.get(url).status_code == 200
                    except httpx.HTTPError:
                        ok = False
                    with lock:
                        counts["requests"] += 1
                        counts["errors"] += not ok
                    stop.wait(0.2)

        threads = [threading.Thread(target=client, daemon=True) for _ in range(args.clients)]
        for t in threads:
            t.start()
        time.sleep(0.5)
        lat: list[float] = []
        with httpx.Client(timeout=600) as c:
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                t0 = time.perf_counter()
                c.get(f"{base}/api/health")
                lat.append(1000 * (time.perf_counter() - t0))
                time.sleep(0.05)
        stop.set()
        for t in threads:
            t.join(120)
        known = httpx.get(f"{base}/api/sequences/09/trajectory", timeout=600).json()
        ms = np.asarray(lat)
        print(
            json.dumps(
                {
                    "clients": args.clients,
                    "trajectory_requests": counts["requests"],
                    "trajectory_errors": counts["errors"],
                    "pairs_computed": len(known["estimated"]["frames"]) - 1,
                    "frames": args.frames,
                    "health_probes": len(lat),
                    "health_p50_ms": round(float(np.percentile(ms, 50)), 1),
                    "health_p99_ms": round(float(np.percentile(ms, 99)), 1),
                    "health_max_ms": round(float(ms.max()), 1),
                }
            )
        )
    finally:
        stop.set()
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
