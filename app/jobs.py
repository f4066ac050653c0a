"""Finetune job records: what was asked, how far it got, the loss terms before and after.

The registry is bounded (the newest :data:`MAX_JOBS` are kept) and holds at most one
running job. It is plain data: the state guards it with its lock and the runner
(:mod:`app.finetune`) fills it in.
"""

from __future__ import annotations

import itertools
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Literal

JobStateName = Literal["queued", "running", "done", "failed", "discarded"]
MAX_JOBS = 64
MIN_LR = 1e-8  # below this Adam's steps vanish (5e-324, a denormal, was accepted)
MAX_FINETUNE_STEPS = 50  # one request's worth of optimiser steps (a few seconds on a CPU)


class JobConflict(RuntimeError):
    """A finetune job is already running."""


@dataclass(frozen=True)
class FinetuneSettings:
    """The GUI's and the page's finetune controls: K steps, Adam's learning rate, the blur."""

    steps: int = 5
    lr: float = 1e-5
    sigma_cells: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.steps, int) and 1 <= self.steps <= MAX_FINETUNE_STEPS):
            raise ValueError(
                f"steps must be an int in [1, {MAX_FINETUNE_STEPS}], got {self.steps!r}"
            )
        if not (MIN_LR <= self.lr <= 1e-2):
            raise ValueError(f"lr must be in [{MIN_LR:g}, 0.01], got {self.lr!r}")
        if not (0.0 <= self.sigma_cells <= 8.0):
            raise ValueError(f"sigma_cells must be in [0, 8], got {self.sigma_cells!r}")


@dataclass
class FinetuneJob:
    id: str
    seq: str
    frame: int
    settings: FinetuneSettings
    state: JobStateName = "queued"
    steps_done: int = 0
    terms_before: dict[str, float] | None = None
    terms_after: dict[str, float] | None = None
    curve: list[dict[str, float]] = field(default_factory=list)
    rolled_back: bool = False
    reason: str | None = None
    error: str | None = None
    model_version_before: int | None = None
    model_version_after: int | None = None
    created_s: float = field(default_factory=time.time)
    finished_s: float | None = None
    # what runs now and how far into the current step it is (0..1): progress moves from
    # the first phase on, not only when a whole step is done (app.finetune)
    phase: str | None = None
    step_fraction: float = 0.0

    @property
    def progress(self) -> float:
        if self.state in ("done", "discarded"):
            return 1.0
        return min((self.steps_done + self.step_fraction) / self.settings.steps, 1.0)

    @property
    def finished(self) -> bool:
        return self.state in ("done", "failed", "discarded")


class JobRegistry:
    def __init__(self) -> None:
        self._jobs: OrderedDict[str, FinetuneJob] = OrderedDict()
        self._ids = itertools.count(1)

    def create(self, seq: str, frame: int, settings: FinetuneSettings) -> FinetuneJob:
        if self.running() is not None:
            raise JobConflict(
                f"finetune job {self.running().id} is still running; wait for it to finish"
            )
        job = FinetuneJob(id=f"ft-{next(self._ids)}", seq=seq, frame=frame, settings=settings)
        self._jobs[job.id] = job
        while len(self._jobs) > MAX_JOBS:
            oldest = next(iter(self._jobs))
            if not self._jobs[oldest].finished:
                break
            del self._jobs[oldest]
        return job

    def get(self, job_id: str) -> FinetuneJob | None:
        return self._jobs.get(job_id)

    def running(self) -> FinetuneJob | None:
        for job in reversed(self._jobs.values()):
            if not job.finished:
                return job
        return None

    def latest(self) -> FinetuneJob | None:
        return next(reversed(self._jobs.values()), None)

    def all(self) -> list[FinetuneJob]:
        return list(self._jobs.values())
