"""What the state caches per frame: the pipeline's flow at once, its analysis and its
renderings made lazily.

Renderings (view PNGs for the page, coloured views and thumbnails for the viewer) are pure
functions of the result, so they are kept beside it and count towards the cache's size.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from flowcore.losses import LossConfig, reweight_losses
from flowcore.pipeline import PairFlow, PairResult


def analysis_settings(config: LossConfig) -> LossConfig:
    """``config`` with its weights ``w_*`` at their defaults: what a pair's flow, masks,
    fit and unweighted loss terms depend on (the weights only re-weight the terms,
    :func:`flowcore.losses.reweight_losses`)."""
    base = LossConfig()
    return dataclasses.replace(
        config,
        **{
            f.name: getattr(base, f.name)
            for f in dataclasses.fields(LossConfig)
            if f.name.startswith("w_")
        },
    )


@dataclass(frozen=True)
class ResultKey:
    """A result depends on the pair, the model's weights (their sha256: a Reset to weights
    already computed with finds their results again) and the loss settings other than the
    weights (:func:`analysis_settings`)."""

    seq: str
    index: int
    weights: str
    analysis: LossConfig  # frozen, hashable; weights at their defaults


@dataclass
class Renderings:
    """Renderings made lazily beside a cached value, each once, under the entry's own lock.

    Values are arrays (made read-only: every client shares them), bytes (PNGs) or
    immutable objects with an ``nbytes`` (the viewer's thumbnails); their size counts towards
    the cache's (:meth:`rendered_nbytes`).
    """

    rendered: dict[str, object] = field(default_factory=dict, kw_only=True)
    lock: threading.RLock = field(
        default_factory=threading.RLock, repr=False, kw_only=True
    )  # renderings nest

    def rendered_nbytes(self) -> int:
        return sum(
            len(v) if isinstance(v, bytes) else int(v.nbytes) for v in list(self.rendered.values())
        )

    def memo(self, name: str, make: Callable[[], object]) -> tuple[object, bool]:
        """The rendering ``name``, made by ``make()`` on first use; (value, newly made)."""
        with self.lock:
            value = self.rendered.get(name)
            if value is not None:
                return value, False
            value = make()
            if isinstance(value, np.ndarray):
                value.flags.writeable = False  # shared by every client: nobody may draw on it
            self.rendered[name] = value
            return value, True


@dataclass(frozen=True)
class AnalysedFlow:
    """What an entry keeps of its :class:`PairFlow` once analysed: the arrays the
    flow-only views and the next pair's grid reuse need (the result holds them too), not
    the frames and network tensors."""

    grid_1: object
    grid_2: object
    flow_fw: np.ndarray


@dataclass
class PairEntry(Renderings):
    """One cached pair: its flow at once, its analysis (losses, masks, fit, boxes, metrics)
    made on first use (:meth:`result`), each once, and its renderings."""

    flow: PairFlow | AnalysedFlow
    key: ResultKey
    analyse: Callable[[PairFlow], PairResult] = field(repr=False)
    _result: PairResult | None = field(default=None, repr=False)
    _analysis_lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _result_nbytes: int | None = field(default=None, repr=False)
    _seen: dict = field(default_factory=dict, repr=False)
    # a leaf lock (nothing is acquired under it): callers hold the state's lock when they
    # ask for a view, and a rendering holds the entry's lock while it takes the state's
    # (after an analysis), so sharing the renderings' lock here would deadlock the two
    _seen_lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def analysed(self) -> bool:
        return self._result is not None

    def seen_with(self, loss_config: LossConfig) -> CachedPair:
        """This entry as seen with ``loss_config``'s weights (the same object each time)."""
        with self._seen_lock:
            hit = self._seen.get(loss_config)
            if hit is None:
                while len(self._seen) >= 4:
                    self._seen.pop(next(iter(self._seen)))
                hit = self._seen[loss_config] = CachedPair(self, loss_config)
            return hit

    def result(self) -> PairResult:
        """The full result (computed on the first call by ``analyse``; a second caller
        waits for the first)."""
        got = self.result_unless_busy(wait=True)
        assert got is not None
        return got

    def result_unless_busy(self, *, wait: bool = False) -> PairResult | None:
        """:meth:`result`, or None without waiting where another thread is computing it."""
        if self._result is None:
            if not self._analysis_lock.acquire(blocking=wait):
                return None
            try:
                if self._result is None:
                    r = self.analyse(self.flow)
                    self._result = r
                    # the frames and the network's tensors are not needed any more
                    self.flow = AnalysedFlow(r.grid_1, r.grid_2, r.flow_fw)
                    self._result_nbytes = None
            finally:
                self._analysis_lock.release()
        return self._result

    def nbytes(self) -> int:
        if self._result_nbytes is None:
            self._result_nbytes = result_nbytes(
                self._result if self._result is not None else self.flow
            )
        return self._result_nbytes + self.rendered_nbytes()


@dataclass
class CachedPair:
    """A cached pair as a client sees it: the shared :class:`PairEntry` with the loss
    terms weighted by the current weights (``result.losses``); renderings are shared."""

    entry: PairEntry
    loss_config: LossConfig
    _result: PairResult | None = field(default=None, repr=False)

    @property
    def key(self) -> ResultKey:
        return self.entry.key

    @property
    def flow(self) -> PairFlow | AnalysedFlow:
        return self.entry.flow

    @property
    def analysed(self) -> bool:
        return self.entry.analysed

    @property
    def result(self) -> PairResult:
        if self._result is None:
            r = self.entry.result()
            self._result = dataclasses.replace(
                r, losses=reweight_losses(r.losses, self.loss_config)
            )
        return self._result

    def memo(self, name, make):
        return self.entry.memo(name, make)

    def nbytes(self) -> int:
        return self.entry.nbytes()


def result_nbytes(result) -> int:
    """Bytes held by the arrays of a result (grids, flows, masks, boxes; any dataclass),
    counted once each."""
    seen: set[int] = set()
    total = 0

    def visit(obj) -> None:
        nonlocal total
        if isinstance(obj, torch.Tensor):
            obj = obj.numpy() if obj.device.type == "cpu" else obj
        if isinstance(obj, np.ndarray):
            if id(obj) not in seen:
                seen.add(id(obj))
                total += obj.nbytes
        elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            for f in dataclasses.fields(obj):
                visit(getattr(obj, f.name))
        elif isinstance(obj, dict):
            for v in obj.values():
                visit(v)

    visit(result)
    return total
