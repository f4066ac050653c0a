"""Computing the next frames ahead while playing, in one background thread, bounded.

The player says which frames it will want next (at most ``config.prefetch_ahead``); a newer
wish replaces the older one, so a jump never leaves a backlog of stale work. Results land
in the state's cache like any other; the state's in-flight table makes a request for a frame
being prefetched wait for that computation instead of starting a second one.
"""

from __future__ import annotations

import logging
import threading

from app.state import AppState

log = logging.getLogger("flowviz.app")


class Prefetcher:
    def __init__(self, state: AppState):
        self._state = state
        self._cv = threading.Condition()
        self._want: tuple[str, list[int]] | None = None
        self._generation = 0
        self._stopped = False
        self._thread: threading.Thread | None = None
        self.computed = 0

    def want(self, seq: str, indices: list[int]) -> None:
        limit = self._state.config.prefetch_ahead
        with self._cv:
            self._want = (seq, [i for i in indices if i > 0][:limit])
            self._generation += 1
            if self._thread is None and not self._stopped:
                self._thread = threading.Thread(
                    target=self._loop, name="flowviz-prefetch", daemon=True
                )
                self._thread.start()
            self._cv.notify()

    def stop(self) -> None:
        with self._cv:
            self._stopped = True
            self._cv.notify()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._want is None and not self._stopped:
                    self._cv.wait()
                if self._stopped:
                    return
                seq, indices = self._want
                generation = self._generation
                self._want = None
            for i in indices:
                with self._cv:
                    if self._stopped or self._generation != generation:
                        break
                if self._state.cached_pair(seq, i) is not None:
                    continue
                try:
                    self._state.pair(seq, i)
                    self.computed += 1
                except Exception:
                    log.exception("prefetch of %s frame %d failed", seq, i)
                    break
