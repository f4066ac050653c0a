"""The pairs' analyses in the background: newest first, a bounded queue, a low OS priority.

After a pair's flow is on screen its analysis (losses, masks, fit: a few hundred ms of one
core) runs here, so the Numbers panel and the trajectory fill in without anyone asking.
A queue run in submission order falls behind while playing: at 10 fps a new pair arrives
every 100 ms, its analysis takes longer, and the backlog grew without bound (50 analyses
after 8 s of playback, which kept the CPU busy long after Pause). So:

- the newest pair is analysed first (the one on screen, or the last one shown);
- at most ``capacity`` wait; the oldest beyond that is dropped (:attr:`dropped`): its
  analysis is made when a client asks for it (the pair's result, the trajectory job);
- the worker thread runs at a lower OS priority (``nice``, Linux), so the network of the
  next frames and the requests of the page get the cores first.

One worker thread, started on the first submission. Plain threading: no web imports.
"""

from __future__ import annotations

import logging
import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable

log = logging.getLogger("flowviz.app")

# how much lower than the server's threads the worker runs (Linux nice increment)
ANALYSIS_NICE = 10


def lower_thread_priority(increment: int) -> bool:
    """Raise the calling thread's nice value by ``increment`` (Linux: each thread has its
    own; threads it starts later inherit it). False where the platform does not allow it."""
    if increment <= 0 or not hasattr(os, "setpriority"):
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + increment)
        return True
    except OSError:
        return False


class AnalysisQueue:
    """Run submitted jobs in one background thread, the newest first, at most ``capacity``
    waiting. A job submitted again under the same key while it waits moves to the front;
    a job's exception is logged by the caller's job itself (this logs and goes on)."""

    def __init__(self, *, capacity: int = 16, nice: int = ANALYSIS_NICE, name: str = "analysis"):
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self._nice = nice
        self._name = name
        self._cv = threading.Condition()
        self._pending: OrderedDict[Hashable, Callable[[], None]] = OrderedDict()
        self._running: Hashable | None = None
        self._closed = False
        self._thread: threading.Thread | None = None
        self.dropped = 0  # jobs dropped because the queue was full
        self.done = 0  # jobs run

    def submit(self, key: Hashable, job: Callable[[], None]) -> bool:
        """Queue ``job`` as the newest; False once closed (nothing is queued then)."""
        with self._cv:
            if self._closed:
                return False
            self._pending.pop(key, None)
            self._pending[key] = job
            while len(self._pending) > self.capacity:
                self._pending.popitem(last=False)
                self.dropped += 1
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._loop, name=f"flowviz-{self._name}", daemon=True
                )
                self._thread.start()
            self._cv.notify()
            return True

    @property
    def pending(self) -> int:
        with self._cv:
            return len(self._pending)

    def idle(self, timeout: float | None = None) -> bool:
        """Wait until nothing waits nor runs (True), or ``timeout`` s pass (False)."""
        with self._cv:
            return self._cv.wait_for(
                lambda: not self._pending and self._running is None, timeout=timeout
            )

    def close(self) -> None:
        """Drop what waits and stop the worker after the job it runs (does not wait for it)."""
        with self._cv:
            self._closed = True
            self._pending.clear()
            self._cv.notify_all()

    def _loop(self) -> None:
        lower_thread_priority(self._nice)
        while True:
            with self._cv:
                while not self._pending and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                key, job = self._pending.popitem(last=True)  # the newest
                self._running = key
            try:
                job()
            except Exception:
                log.exception("background %s of %r failed", self._name, key)
            finally:
                with self._cv:
                    self._running = None
                    self.done += 1
                    self._cv.notify_all()
