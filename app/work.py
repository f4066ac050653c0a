"""Long work (trajectory pairs, extractions) as jobs: one worker, a bounded queue, progress,
cancellation.

A request that needs long work submits a :class:`WorkJob` and returns (the trajectory) or
waits for it (an extraction), instead of computing in its own server thread: 44 clients
asking for a trajectory used to occupy every worker thread for minutes, so ``/api/health``
waited 25 s, and the pairs went on being computed after the clients had gone.

The one worker thread runs one *step* of the job at the head of the queue (one pair, one
extraction), then moves an unfinished job to the back, so a short job never waits behind
all of a long one. Between steps it drops a job that was cancelled (``DELETE
/api/work/{id}``) or whose lease ran out: a trajectory job lives only while some client
keeps asking for it (each ``GET .../trajectory?compute_to=`` renews it). At most
:data:`MAX_QUEUED` jobs wait; one more is :class:`WorkBusy` (503). Finished jobs are kept
(the newest :data:`MAX_KEPT`) for ``GET /api/work/{id}``.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

log = logging.getLogger("flowviz.app")

WorkStateName = Literal["queued", "running", "done", "failed", "cancelled"]
MAX_QUEUED = 8
MAX_KEPT = 64
LEASE_S = 20.0


class WorkBusy(RuntimeError):
    """The long-work queue is full."""


class UnknownWork(LookupError):
    pass


@dataclass
class WorkJob:
    """One job. ``step()`` does one bounded piece of work and says whether the job is done;
    ``done``/``total`` count the pieces (``total`` may grow while the job runs)."""

    id: str
    kind: str
    seq: str
    step: Callable[[WorkJob], bool] = field(repr=False, compare=False)
    key: tuple = ()
    target: int | None = None
    state: WorkStateName = "queued"
    done: int = 0
    total: int = 1
    reason: str | None = None
    error: str | None = None
    result: object = field(default=None, repr=False, compare=False)
    lease_s: float | None = None
    created_s: float = field(default_factory=time.time)
    seen_s: float = field(default_factory=time.monotonic)
    finished_s: float | None = None
    cancel_requested: bool = False

    @property
    def finished(self) -> bool:
        return self.state in ("done", "failed", "cancelled")

    @property
    def progress(self) -> float:
        if self.state == "done":
            return 1.0
        return min(self.done / self.total, 1.0) if self.total > 0 else 0.0


class WorkQueue:
    def __init__(
        self,
        *,
        max_queued: int = MAX_QUEUED,
        name: str = "flowviz-work",
        on_change: Callable[[WorkJob], None] | None = None,
    ):
        """``on_change(job)`` (a copy) is called after each step and when a job ends, in the
        worker thread, outside the queue's lock."""
        self._on_change = on_change
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queue: deque[WorkJob] = deque()
        self._jobs: OrderedDict[str, WorkJob] = OrderedDict()
        self._ids = itertools.count(1)
        self._max_queued = max_queued
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # -- requests -----------------------------------------------------------------------------
    def submit(
        self,
        kind: str,
        seq: str,
        step: Callable[[WorkJob], bool],
        *,
        key: tuple = (),
        target: int | None = None,
        total: int = 1,
        lease_s: float | None = None,
        prefix: str = "wk",
    ) -> WorkJob:
        with self._lock:
            if self._closed:
                raise WorkBusy("the server is shutting down")
            if len(self._queue) >= self._max_queued:
                raise WorkBusy(
                    f"{len(self._queue)} long jobs are queued already (the limit); "
                    "try again when one has finished"
                )
            job = WorkJob(
                id=f"{prefix}-{next(self._ids)}",
                kind=kind,
                seq=seq,
                step=step,
                key=key,
                target=target,
                total=total,
                lease_s=lease_s,
            )
            self._jobs[job.id] = job
            self._queue.append(job)
            self._trim()
            self._wake.notify()
            return replace(job)

    def find(self, kind: str, key: tuple) -> WorkJob | None:
        """The unfinished job of this kind and key (a copy), if any."""
        with self._lock:
            for job in self._jobs.values():
                if job.kind == kind and job.key == key and not job.finished:
                    return replace(job)
        return None

    def renew(self, job_id: str, **fields) -> WorkJob | None:
        """Renew a job's lease (and update fields such as ``target``, ``total``)."""
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None or job.finished:
                return None if job is None else replace(job)
            job.seen_s = time.monotonic()
            for k, v in fields.items():
                setattr(job, k, v)
            return replace(job)

    def get(self, job_id: str) -> WorkJob | None:
        with self._lock:
            job = self._jobs.get(job_id)
            return None if job is None else replace(job)

    def all(self) -> list[WorkJob]:
        with self._lock:
            return [replace(j) for j in self._jobs.values()]

    def cancel(self, job_id: str) -> WorkJob:
        """Stop a job before its next step (a running step finishes first)."""
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                raise UnknownWork(f"no long job {job_id!r}")
            if not job.finished:
                job.cancel_requested = True
                if job.state == "queued" and job in self._queue:
                    self._queue.remove(job)
                    self._finish(job, "cancelled", reason="cancelled before it started")
                self._wake.notify()
            return replace(job)

    def wait(self, job_id: str, timeout_s: float) -> WorkJob | None:
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while True:
                job = self._jobs.get(job_id)
                if job is None or job.finished:
                    return None if job is None else replace(job)
                left = deadline - time.monotonic()
                if left <= 0:
                    return replace(job)
                self._wake.wait(left)

    def run(self, kind: str, seq: str, fn: Callable[[], object], *, queue_wait_s: float = 60.0):
        """Run ``fn`` as a one-step job and return its value (or raise its exception) in the
        calling thread. A job still queued after ``queue_wait_s`` is cancelled: WorkBusy."""

        def step(job: WorkJob) -> bool:
            try:
                job.result = ("ok", fn())
            except Exception as exc:
                job.result = ("error", exc)
            job.done = 1
            return True

        job = self.submit(kind, seq, step, prefix="ex")
        waited = self.wait(job.id, queue_wait_s)
        if waited is not None and waited.state == "queued":
            self.cancel(job.id)
        with self._lock:
            while not self._jobs[job.id].finished:
                self._wake.wait()
            final = self._jobs[job.id]
            outcome, final.result = final.result, None
        if final.state == "cancelled" or outcome is None:
            raise WorkBusy(f"the {kind} waited {queue_wait_s:.0f} s for its turn; try again")
        status, value = outcome
        if status == "error":
            raise value
        return value

    def close(self) -> None:
        with self._lock:
            self._closed = True
            for job in list(self._queue):
                self._finish(job, "cancelled", reason="the server stopped")
            self._queue.clear()
            self._wake.notify_all()
        self._thread.join(timeout=10.0)

    # -- the worker -----------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                job = self._queue.popleft()
                stale = job.lease_s is not None and time.monotonic() - job.seen_s > job.lease_s
                if job.cancel_requested or stale:
                    why = "cancelled" if job.cancel_requested else "no client asked for it"
                    self._finish(job, "cancelled", reason=f"{why}; stopped after {job.done} steps")
                    continue
                job.state = "running"
            try:
                finished = job.step(job)
                error = None
            except Exception as exc:  # a failed step fails its job, never the worker
                log.exception("long job %s failed", job.id)
                finished, error = True, f"{type(exc).__name__}: {exc}"
            with self._lock:
                if error is not None:
                    self._finish(job, "failed", error=error)
                elif finished:
                    self._finish(job, "done")
                elif self._closed:
                    self._finish(job, "cancelled", reason="the server stopped")
                else:
                    self._queue.append(job)  # round robin: one step per turn
                changed = replace(job)
            self._notify(changed)

    def _notify(self, job: WorkJob) -> None:
        if self._on_change is None:
            return
        try:
            self._on_change(job)
        except Exception:  # a broken listener must not stop the worker
            log.exception("long job listener failed on %s", job.id)

    def _finish(self, job: WorkJob, state: WorkStateName, **fields) -> None:
        job.state = state
        job.finished_s = time.time()
        for k, v in fields.items():
            setattr(job, k, v)
        self._wake.notify_all()

    def _trim(self) -> None:
        while len(self._jobs) > MAX_KEPT:
            oldest_id = next(iter(self._jobs))
            if not self._jobs[oldest_id].finished:
                break
            del self._jobs[oldest_id]
