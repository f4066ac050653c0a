"""What the state caches per frame: the pipeline's result and its renderings, made lazily.

Renderings (view PNGs for the page, coloured views and thumbnails for the viewer) are pure
functions of the result, so they are kept beside it and count towards the cache's size.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flowcore.losses import LossConfig
from flowcore.pipeline import PairResult


@dataclass(frozen=True)
class ResultKey:
    """A result depends on the pair, the weights of the model and the loss settings."""

    seq: str
    index: int
    model_version: int
    loss_config: LossConfig  # frozen, hashable


@dataclass
class Renderings:
    """Renderings made lazily beside a cached value, each once, under the entry's own lock.

    Values are arrays (made read-only: every client shares them) or bytes (PNGs); their
    size counts towards the cache's (:meth:`rendered_nbytes`).
    """

    rendered: dict[str, np.ndarray | bytes] = field(default_factory=dict, kw_only=True)
    lock: threading.RLock = field(
        default_factory=threading.RLock, repr=False, kw_only=True
    )  # renderings nest

    def rendered_nbytes(self) -> int:
        return sum(
            v.nbytes if isinstance(v, np.ndarray) else len(v) for v in list(self.rendered.values())
        )

    def memo(
        self, name: str, make: Callable[[], np.ndarray | bytes]
    ) -> tuple[np.ndarray | bytes, bool]:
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


@dataclass
class CachedPair(Renderings):
    result: PairResult
    key: ResultKey
    _result_nbytes: int | None = field(default=None, repr=False)

    def nbytes(self) -> int:
        if self._result_nbytes is None:
            self._result_nbytes = result_nbytes(self.result)
        return self._result_nbytes + self.rendered_nbytes()


def result_nbytes(result) -> int:
    """Bytes held by the arrays of a result (grids, flows, masks, boxes; any dataclass),
    counted once each."""
    seen: set[int] = set()
    total = 0

    def visit(obj) -> None:
        nonlocal total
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
