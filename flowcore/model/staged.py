"""The network in stages, for the app's first image (issue 19).

:meth:`FlowPipeline.infer` runs both directions of a pair at once on the tiles of both
grids. What a person waits for when moving to a frame is less: the forward flow
f_{2<-1} (the scene-flow image); the backward flow is needed only by the analysis
(occlusion, the losses), which comes after the image. And when stepping or playing forward,
frame i's grid was already encoded as the previous pair's second grid. So here:

- :class:`GridEncodings` keeps the encoder features of the last few grids, keyed by the
  grid object itself (weakly), the model and its weights' version, the tile layout and
  the precision; the shared encoder (half of a pass) then sees each grid once per
  sequence instead of twice per pair;
- :class:`StagedPair` computes the forward direction first and the backward one when it is
  first asked for (:class:`Deferred`), from the same features.

The numbers are those of :meth:`FlowPipeline.infer` up to the last digits oneDNN gives for
a different batch (tested). Only PyTorch eager runs in stages; the graph runtimes of
:mod:`flowcore.model.runtime` take whole pairs.
"""

from __future__ import annotations

import threading
import time
import weakref
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import torch

from flowcore.model.flownetc import upsample_flow
from flowcore.model.tiling import TileLayout


def weights_version(model: torch.nn.Module) -> int | None:
    """A number that changes whenever a parameter or buffer of ``model`` is written in place
    (an optimiser step, ``load_state_dict``): the sum of their version counters. None for
    a model built under ``torch.inference_mode`` (its tensors keep no counter: then nothing
    is cached for it)."""
    try:
        return sum(t._version for t in model.parameters()) + sum(
            t._version for t in model.buffers()
        )
    except RuntimeError:
        return None


class Deferred:
    """A value computed once, on first :meth:`get`, by whichever thread asks first (the
    others wait for it); ``elapsed_ms`` says what computing it took."""

    def __init__(self, make: Callable[[], Any]):
        self._make: Callable[[], Any] | None = make
        self._value: Any = None
        self._lock = threading.Lock()
        self.elapsed_ms: float | None = None

    @classmethod
    def ready(cls, value: Any) -> Deferred:
        d = cls(lambda: value)
        d.get()
        d.elapsed_ms = 0.0
        return d

    @property
    def done(self) -> bool:
        return self._make is None

    def get(self) -> Any:
        with self._lock:
            if self._make is not None:
                t0 = time.perf_counter()
                self._value = self._make()
                self.elapsed_ms = round(1000.0 * (time.perf_counter() - t0), 2)
                self._make = None  # drops what the computation held
            return self._value


class GridEncodings:
    """Encoder features of the ``capacity`` most recently encoded grids.

    Keyed by the grid object (a :class:`flowcore.grid.GridMap`, held weakly: a grid that is
    gone can never be asked for again, and a new grid object is a new key even for the
    same frame), the model (weakly) and :func:`weights_version`, the tile layout and the
    precision. Thread-safe; an encoding is computed outside the lock.
    """

    def __init__(self, capacity: int = 4):
        self.capacity = capacity
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple, tuple[weakref.ref, weakref.ref, dict]] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(
        self,
        grid_obj: object,
        model: torch.nn.Module,
        layout_key: tuple,
        precision: str,
        encode: Callable[[], dict],
    ) -> dict:
        version = weights_version(model)
        if version is None:
            return encode()
        key = (id(grid_obj), id(model), version, layout_key, precision)
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None and hit[0]() is grid_obj and hit[1]() is model:
                self._entries.move_to_end(key)
                self.hits += 1
                return hit[2]
            self.misses += 1
        feats = encode()
        with self._lock:
            self._entries[key] = (weakref.ref(grid_obj), weakref.ref(model), feats)
            self._entries.move_to_end(key)
            dead = [k for k, (g, m, _) in self._entries.items() if g() is None or m() is None]
            for k in dead:
                del self._entries[k]
            while len(self._entries) > self.capacity:
                self._entries.popitem(last=False)
        return feats


class StagedPair:
    """One pair's flows from per-grid encodings: :meth:`forward` f_{2<-1} at frame-1 cells,
    :meth:`backward` f_{1<-2} at frame-2 cells, each (B, 2, H, W) float32 in cells, on the
    tiles of ``tile`` cells (None: the whole grid) blended as :func:`tiled_pair_flow` does.

    ``grid_1`` / ``grid_2`` are the objects the inputs x1, x2 (B, C, H, W) were made from
    (the keys of ``encodings``); None = not cached.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        x1: torch.Tensor,
        x2: torch.Tensor,
        *,
        tile: int | None,
        overlap: int,
        bf16: bool,
        encodings: GridEncodings | None = None,
        grid_1: object | None = None,
        grid_2: object | None = None,
    ):
        if x1.shape != x2.shape or x1.ndim != 4:
            raise ValueError(
                f"x1, x2 must be equal (B, C, H, W), got {tuple(x1.shape)}, {tuple(x2.shape)}"
            )
        self.model = model
        self.bf16 = bf16
        self.b = x1.shape[0]
        self.layout = TileLayout.of(x1.shape[-2], x1.shape[-1], tile, overlap)
        self._layout_key = (tile, overlap, tuple(x1.shape))
        self.tiles_1 = self.layout.cut(x1)
        self.tiles_2 = self.layout.cut(x2)
        self.feats_1 = self._encoded(self.tiles_1, grid_1, encodings)
        self.feats_2 = self._encoded(self.tiles_2, grid_2, encodings)

    def _context(self):
        return torch.autocast(self.tiles_1.device.type, dtype=torch.bfloat16, enabled=self.bf16)

    def _encoded(self, tiles: torch.Tensor, grid_obj, encodings: GridEncodings | None) -> dict:
        def encode() -> dict:
            with torch.inference_mode(), self._context():
                return self.model.encode(tiles)

        if encodings is None or grid_obj is None:
            return encode()
        precision = "bf16" if self.bf16 else "fp32"
        return encodings.get(grid_obj, self.model, self._layout_key, precision, encode)

    def _direction(self, feats_a: dict, feats_b: dict, tiles_a: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode(), self._context():
            finest = self.model.flows_from_features(feats_a, feats_b, tiles_a)[0].float()
            flow = upsample_flow(finest, tiles_a.shape[-2:])
        return self.layout.blend(flow, self.b)

    def forward(self) -> torch.Tensor:
        return self._direction(self.feats_1, self.feats_2, self.tiles_1)

    def backward(self) -> torch.Tensor:
        return self._direction(self.feats_2, self.feats_1, self.tiles_2)


def can_stage(model: torch.nn.Module) -> bool:
    """Whether ``model`` offers the split :class:`StagedPair` needs (FlowNetC does)."""
    return hasattr(model, "encode") and hasattr(model, "flows_from_features")
