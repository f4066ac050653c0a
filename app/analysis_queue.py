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
  next frames and the requests of the page get the cores first;
- while the state plays (``throttled``), the worker rests after each job so that its jobs
  take at most :data:`THROTTLED_DUTY` of the time: a lower priority does not keep it from
  holding Python's interpreter lock, which the played frames' threads need too.

One worker thread, started on the first submission. :meth:`AnalysisQueue.call` runs a
job a caller waits for on the same worker, before the background ones: the state sends
every analysis there, and the camera store (``app.camera``) has a queue of its own for
the camera flows and the twin's camera images. Plain threading: no web imports.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable
from typing import TypeVar

log = logging.getLogger("flowviz.app")

T = TypeVar("T")

# the share of the time the worker's jobs may take while throttled (playing)
THROTTLED_DUTY = 0.3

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

    def __init__(
        self,
        *,
        capacity: int = 16,
        nice: int = ANALYSIS_NICE,
        name: str = "analysis",
        throttled: Callable[[], bool] | None = None,
        duty: float = THROTTLED_DUTY,
    ):
        """``throttled()`` true (the state is playing): after each job the worker rests
        until its jobs have taken at most ``duty`` of the time (the OS priority does not
        stop it holding Python's interpreter lock, which the played frames' threads need)."""
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        if not 0.0 < duty <= 1.0:
            raise ValueError(f"duty must be in (0, 1], got {duty}")
        self.capacity = capacity
        self._throttled = throttled
        self._duty = duty
        self._nice = nice
        self._name = name
        self._cv = threading.Condition()
        self._pending: OrderedDict[Hashable, Callable[[], None]] = OrderedDict()
        # asked for by a caller who waits (:meth:`call`): run first, in order, never dropped
        self._urgent: deque[Callable[[], None]] = deque()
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
            self._start()
            self._cv.notify()
            return True

    def call(self, fn: Callable[[], T]) -> T:
        """``fn()`` on the worker, before any background job, the caller waiting for its
        value (or its exception). Run in the caller's thread where that is the worker
        itself or the queue is closed. So every analysis runs on one thread, at the lower
        priority: the network of the frames being played keeps the cores."""
        thread = self._thread
        if thread is threading.current_thread() or (thread is not None and not thread.is_alive()):
            return fn()  # on the worker itself, or a worker that is gone: nothing would run it
        done = threading.Event()
        out: list = []

        def job() -> None:
            try:
                out.append((True, fn()))
            except BaseException as exc:  # handed to the caller, who raises it
                out.append((False, exc))
            finally:
                done.set()

        with self._cv:
            if self._closed:
                queued = False
            else:
                self._urgent.append(job)
                self._start()
                self._cv.notify()
                queued = True
        if not queued:
            return fn()
        done.wait()
        ok, value = out[0]
        if not ok:
            raise value
        return value

    def _start(self) -> None:  # under self._cv
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._loop, name=f"flowviz-{self._name}", daemon=True
            )
            self._thread.start()

    @property
    def pending(self) -> int:
        with self._cv:
            return len(self._pending)

    def idle(self, timeout: float | None = None) -> bool:
        """Wait until nothing waits nor runs (True), or ``timeout`` s pass (False)."""
        with self._cv:
            return self._cv.wait_for(
                lambda: not self._pending and not self._urgent and self._running is None,
                timeout=timeout,
            )

    def close(self, timeout: float = 30.0) -> None:
        """Drop what waits, let the job that runs end (at most ``timeout`` s) and stop the
        worker: a worker still inside the network when the interpreter exits aborts it."""
        with self._cv:
            self._closed = True
            self._pending.clear()
            self._cv.notify_all()  # urgent jobs still run: their callers wait for them
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)

    def _loop(self) -> None:
        lower_thread_priority(self._nice)
        while True:
            with self._cv:
                while not self._pending and not self._urgent and not self._closed:
                    self._cv.wait()
                if self._urgent:  # a caller waits for it (run even when closing)
                    key, job = "asked", self._urgent.popleft()
                elif self._closed:
                    return
                else:
                    key, job = self._pending.popitem(last=True)  # the newest
                self._running = key
            t0 = time.monotonic()
            try:
                job()
            except BaseException:  # the worker goes on: callers wait for it
                log.exception("background %s of %r failed", self._name, key)
            finally:
                with self._cv:
                    self._running = None
                    self.done += 1
                    self._cv.notify_all()
            self._rest(time.monotonic() - t0)

    def _rest(self, took_s: float) -> None:
        """While throttled, wait ``took_s * (1 / duty - 1)`` (less if it stops, or closes)."""
        if self._throttled is None or self._duty >= 1.0:
            return
        until = time.monotonic() + took_s * (1.0 / self._duty - 1.0)
        while not self._closed and self._throttled():
            left = until - time.monotonic()
            if left <= 0:
                return
            with self._cv:
                self._cv.wait(min(left, 0.05))
