"""``flowviz bench shutdown --json``: Ctrl-C on a server with a page's long-polls open.

Each run starts ``flowviz serve``'s server (:func:`app.server.serve`; twin 09 with a small
untrained network, so start-up is quick) in a child process, opens the two long-polls an
open page holds (the change feed and the frame's), sends SIGINT and times the exit. The
reference, side by side in the same run, is the shutdown before issue 17: uvicorn's own
(the child restores ``uvicorn.Server.handle_exit``: it waits the graceful timeout for the
polls, then cancels them, an HTTP 500 each and a ``CancelledError`` traceback), then the
interpreter's full teardown (no ``os._exit``). Reported: the median seconds
from SIGINT to exit, to the polls' answers, their status codes, whether a traceback was
printed, and ``ratio`` = reference / flowviz exit time.
"""

from __future__ import annotations

import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The child serves as ``flowviz serve`` does (``end_process``: os._exit once all stopped);
# the reference child is the shutdown before issue 17: uvicorn's own (polls cancelled after
# the graceful timeout) and the interpreter's full teardown.
CHILD = r"""
import sys
sys.path.insert(0, {root!r})
from app.bench_load import _make_state
from app.config import ServeConfig
from app.server import serve
if {reference!r}:
    import uvicorn
    import app.server
    app.server._Uvicorn.handle_exit = uvicorn.Server.handle_exit  # uvicorn's own shutdown
config = ServeConfig(seq="09", host="127.0.0.1", port={port}, viser_port={viser_port})
sys.exit(serve(_make_state(config, small=True), config, end_process={end_process!r}))
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _once(*, reference: bool) -> dict:
    import httpx

    port, viser_port = _free_port(), _free_port()
    script = CHILD.format(
        root=str(ROOT),
        reference=reference,
        end_process=not reference,
        port=port,
        viser_port=viser_port,
    )
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 300
        while True:
            try:
                if httpx.get(f"{base}/api/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"bench shutdown: no server came up at {base}") from None
                time.sleep(0.2)
        cursor = httpx.get(f"{base}/api/changes", timeout=10).json()["cursor"]
        version = httpx.get(f"{base}/api/current", timeout=10).json()["version"]
        answers: dict[str, tuple[int | str, float]] = {}

        def poll(name: str, url: str) -> None:
            try:
                r = httpx.get(url, timeout=60)
                answers[name] = (r.status_code, time.monotonic())
            except httpx.HTTPError as exc:
                answers[name] = (type(exc).__name__, time.monotonic())

        threads = [
            threading.Thread(
                target=poll, args=("changes", f"{base}/api/changes?after={cursor}&timeout=30")
            ),
            threading.Thread(
                target=poll, args=("current", f"{base}/api/current?after={version}&timeout=30")
            ),
        ]
        for t in threads:
            t.start()
        time.sleep(0.5)  # both polls are waiting
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        exit_s = time.monotonic() - t0
        for t in threads:
            t.join(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return {
        "exit_s": exit_s,
        "poll_answer_s": max(at - t0 for _, at in answers.values()),
        "poll_status": sorted({str(s) for s, _ in answers.values()}),
        "traceback": "Traceback" in err or "CancelledError" in err,
        "returncode": proc.returncode,
    }


def _summary(runs: list[dict]) -> dict:
    return {
        "exit_s": round(statistics.median(r["exit_s"] for r in runs), 2),
        "exit_s_runs": [round(r["exit_s"], 2) for r in runs],
        "poll_answer_s": round(statistics.median(r["poll_answer_s"] for r in runs), 2),
        "poll_status": sorted({s for r in runs for s in r["poll_status"]}),
        "traceback": any(r["traceback"] for r in runs),
        "returncodes": sorted({r["returncode"] for r in runs}),
    }


def run(*, repeats: int = 3) -> dict:
    print(
        f"bench shutdown: {repeats} x 2 servers, SIGINT with 2 long-polls open ...", file=sys.stderr
    )
    ours, ref = [], []
    for _ in range(repeats):  # interleaved: the machine's load hits both alike
        ref.append(_once(reference=True))
        ours.append(_once(reference=False))
    flowviz, reference = _summary(ours), _summary(ref)
    return {
        "bench": "shutdown",
        "repeats": repeats,
        "flowviz": flowviz,
        "reference": {
            **reference,
            "what": "before issue 17: uvicorn's own shutdown (polls cancelled), full teardown",
        },
        "ratio": round(reference["exit_s"] / max(flowviz["exit_s"], 1e-9), 2),
        "bf16": False,
        "precision": "fp32",
    }
