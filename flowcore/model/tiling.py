"""Inference on overlapping tiles of the training window's size.

A network trained on ``crop_cells`` x ``crop_cells`` windows never saw a cell more than
``crop_cells / 2`` cells from the zero padding of a border; FlowNetC's receptive field is
larger than that, so on the whole 400 x 400 grid its deep features are out of distribution.
Measured with the shipped checkpoint (128-cell windows) on twin 09, frames 0-300 every
third: static EPE 0.96 m on the whole grid in one pass, 0.12 m on 144-cell tiles overlapping
by at least 16 (docs/model.md). Tiles are blended with weights that ramp linearly over the
overlap, so the seams are continuous.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

# (x_a, x_b) (N, C, h, w) -> flow_{b<-a} (N, 2, h, w) in cells at full resolution
TileFlowFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def tile_starts(size: int, tile: int, overlap: int) -> list[int]:
    """First index of each tile along an axis of ``size`` cells: the fewest tiles of
    ``tile`` cells that overlap by at least ``overlap``, spread evenly, the first at 0 and
    the last flush with the end (400 cells, tile 160, overlap 16: 0, 120, 240)."""
    if tile < 1 or not 0 <= overlap < tile:
        raise ValueError(f"need tile >= 1 and 0 <= overlap < tile, got {tile}, {overlap}")
    if size <= tile:
        return [0]
    n = 1 + math.ceil((size - tile) / (tile - overlap))
    return sorted({round(k * (size - tile) / (n - 1)) for k in range(n)})


def axis_overlap(starts: list[int], tile: int) -> int:
    """The smallest overlap between neighbouring tiles (0 for a single tile)."""
    return min((tile - (b - a) for a, b in zip(starts, starts[1:], strict=False)), default=0)


def blend_ramp(tile: int, overlap: int, *, dtype=torch.float32) -> torch.Tensor:
    """(tile,) weights along one axis: 1 inside, ramping down to 1 / (2 overlap) at the
    ends (all ones without overlap)."""
    i = torch.arange(tile, dtype=dtype)
    if overlap <= 0:
        return torch.ones(tile, dtype=dtype)
    return torch.clamp(torch.minimum(i + 0.5, tile - i - 0.5) / overlap, max=1.0)


def tile_origins(h: int, w: int, tile: int, overlap: int) -> list[tuple[int, int]]:
    """(row, col) of every tile of an (h, w) grid, row-major; tiles are min(tile, h) x
    min(tile, w) cells (the layout :func:`tiled_flow` uses, :class:`TileLayout`)."""
    return list(TileLayout.of(h, w, tile, overlap).origins)


def split_tiles(x: torch.Tensor, tile: int, overlap: int = 16) -> torch.Tensor:
    """(B, C, H, W) -> (n * B, C, th, tw): the tiles of :func:`tile_origins`, tile-major."""
    h, w = x.shape[-2:]
    return TileLayout.of(h, w, tile, overlap).cut(x)


def _cut(x: torch.Tensor, origins: list[tuple[int, int]], th: int, tw: int) -> torch.Tensor:
    return torch.cat([x[..., r : r + th, c : c + tw] for r, c in origins])


# (x_1, x_2) (N, C, h, w) -> (flow_{2<-1}, flow_{1<-2}), each (N, 2, h, w) in cells
TilePairFn = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def tiled_flow(
    flow_fn: TileFlowFn,
    x1: torch.Tensor,
    x2: torch.Tensor,
    *,
    tile: int,
    overlap: int = 16,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`tiled_pair_flow` for a one-direction ``flow_fn``, called once on the batch of
    both directions (``flow_fn(cat(a, b), cat(b, a))``)."""

    def pair_fn(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = flow_fn(torch.cat([a, b]), torch.cat([b, a]))
        return f[: a.shape[0]], f[a.shape[0] :]

    return tiled_pair_flow(pair_fn, x1, x2, tile=tile, overlap=overlap)


def tiled_pair_flow(
    pair_fn: TilePairFn,
    x1: torch.Tensor,
    x2: torch.Tensor,
    *,
    tile: int,
    overlap: int = 16,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward and backward flow of (B, C, H, W) grids from tiles, one batched call.

    Returns flow_{2<-1} at frame-1 cells and flow_{1<-2} at frame-2 cells, each (B, 2, H, W)
    in cells. A grid no larger than ``tile`` is one tile (the plain whole-grid pass).
    """
    if x1.shape != x2.shape or x1.ndim != 4:
        raise ValueError(
            f"x1, x2 must be equal (B, C, H, W), got {tuple(x1.shape)}, {tuple(x2.shape)}"
        )
    b, _, h, w = x1.shape
    layout = TileLayout.of(h, w, tile, overlap)  # one tile: the grid itself, no blending
    fw, bw = pair_fn(layout.cut(x1), layout.cut(x2))  # (n * B, 2, th, tw) each
    return layout.blend(fw, b), layout.blend(bw, b)


@dataclass(frozen=True)
class TileLayout:
    """The tiles of an (h, w) grid (:func:`tile_origins`) and their blending weights."""

    h: int
    w: int
    th: int
    tw: int
    origins: tuple[tuple[int, int], ...]
    ramp_r: torch.Tensor  # (th,)
    ramp_c: torch.Tensor  # (tw,)

    @classmethod
    def of(cls, h: int, w: int, tile: int | None, overlap: int = 16) -> TileLayout:
        """The layout for ``tile``-cell tiles; one tile of the whole grid when ``tile`` is
        None or the grid is no larger."""
        if tile is None or (h <= tile and w <= tile):
            return cls(h, w, h, w, ((0, 0),), torch.ones(h), torch.ones(w))
        th, tw = min(tile, h), min(tile, w)
        overlap = min(overlap, th - 1, tw - 1)
        rows, cols = tile_starts(h, th, overlap), tile_starts(w, tw, overlap)
        origins = tuple((r, c) for r in rows for c in cols)  # as tile_origins
        return cls(
            h,
            w,
            th,
            tw,
            origins,
            blend_ramp(th, axis_overlap(rows, th)),
            blend_ramp(tw, axis_overlap(cols, tw)),
        )

    def cut(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, h, w) -> (n * B, C, th, tw), tile-major (the grid itself for one tile)."""
        if len(self.origins) == 1:
            return x
        return _cut(x, list(self.origins), self.th, self.tw)

    def blend(self, tiles: torch.Tensor, b: int) -> torch.Tensor:
        """(n * B, C, th, tw) per-tile values -> (B, C, h, w), blended over the overlaps."""
        if len(self.origins) == 1:
            return tiles
        th, tw = self.th, self.tw
        wt = (self.ramp_r[:, None] * self.ramp_c[None, :]).to(tiles)
        out = tiles.new_zeros(b, tiles.shape[1], self.h, self.w)
        wsum = tiles.new_zeros(1, 1, self.h, self.w)
        for k, (r, c) in enumerate(self.origins):
            out[:, :, r : r + th, c : c + tw] += tiles[k * b : (k + 1) * b] * wt
            wsum[..., r : r + th, c : c + tw] += wt
        return out / wsum
