"""Play: advance the current frame at the chosen rate, never faster than frames compute.

The next frame's result is computed (or taken from the cache) before the frame is shown,
so both UIs always find it ready; the frames after it are handed to the prefetcher. If
someone moves the frame while playing, playing continues from there. At the end it wraps
to frame 1 (frame 0 has no pair). The player listens to the state: a change that starts
playing wakes it.
"""

from __future__ import annotations

import logging
import threading
import time

from app.prefetch import Prefetcher
from app.state import AppState, StateEvent

log = logging.getLogger("flowviz.app")


class Player:
    def __init__(self, state: AppState, prefetcher: Prefetcher):
        self._state = state
        self._prefetcher = prefetcher
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._start_lock = threading.Lock()
        self._unsubscribe = state.subscribe(self._on_event)

    def _on_event(self, event: StateEvent) -> None:
        if event.kind == "current" and event.current.playing:
            self.wake()

    def wake(self) -> None:
        with self._start_lock:
            if self._thread is None and not self._stop.is_set():
                self._thread = threading.Thread(
                    target=self._loop, name="flowviz-player", daemon=True
                )
                self._thread.start()
        self._wake.set()

    def stop(self) -> None:
        self._unsubscribe()
        self._stop.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)

    def _loop(self) -> None:
        state = self._state
        due: float | None = None  # when the next frame is due (monotonic s); None: paused
        while not self._stop.is_set():
            cur = state.current
            if not cur.playing:
                due = None
                self._wake.wait(timeout=0.5)
                self._wake.clear()
                continue
            n = len(state.sequence(cur.seq))
            if n < 2:
                state.set_current(playing=False)
                continue
            nxt = cur.frame + 1 if cur.frame + 1 < n else 1
            ahead = [(nxt + k - 1) % (n - 1) + 1 for k in range(1, state.config.prefetch_ahead + 1)]
            self._prefetcher.want(cur.seq, ahead)
            period = 1.0 / cur.fps
            if due is None:
                due = time.monotonic() + period
            try:
                state.pair(cur.seq, nxt)
            except Exception:
                log.exception("playing stopped: frame %d of %s failed", nxt, cur.seq)
                state.set_current(playing=False)
                continue
            # Frames are due on a fixed clock, so the time spent showing one (the change
            # event, its listeners) does not add up from frame to frame; a frame that was
            # late restarts the clock instead of making later frames catch up in a burst.
            now = time.monotonic()
            if due - now > 0 and self._stop.wait(due - now):
                return
            due = max(due, now) + period
            latest = state.current
            if latest.playing and (latest.seq, latest.frame) == (cur.seq, cur.frame):
                state.set_current(frame=nxt)
