"""Training pairs: (frame i, frame i+1) of the twin sequences, gridded and augmented.

Which pairs a step sees is a function of (seed, step, rank) only: the global sample
position ``p = (step * world_size + rank) * batch_size + k`` indexes into epoch
``p // n``'s permutation of the ``n`` pairs (one permutation per epoch, seeded), so ranks
see disjoint shards of every epoch, and a resumed run sees exactly what an uninterrupted
one would.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence as Seq

import numpy as np
import torch

from flowcore.frame import Sequence
from flowcore.grid import GridConfig, compute_grid, normalise_layers
from flowcore.grid.spec import GridSpec
from flowcore.train.augment import PairAugmentation, rotate_points, sample_augmentation, shift_grid
from flowcore.train.config import AugmentConfig, DataConfig


class PairSource:
    """Frame pairs of several sequences, with a small LRU of loaded scans."""

    def __init__(
        self,
        data: DataConfig,
        spec: GridSpec,
        *,
        augment: AugmentConfig = AugmentConfig(),
        grid_config: GridConfig = GridConfig(),
        sequences: Seq[Sequence] | None = None,
        cache_frames: int = 64,
    ):
        self.spec, self.augment, self.grid_config = spec, augment, grid_config
        self.crop_cells = data.crop_cells
        if self.crop_cells is not None and self.crop_cells > min(spec.shape):
            raise ValueError(
                f"data.crop_cells {self.crop_cells} exceeds the grid ({spec.shape[0]} x {spec.shape[1]})"
            )
        if sequences is None:
            from flowcore.sources import open_sequence

            sequences = [open_sequence(s, None, seed=data.seed) for s in data.twin_sequences]
            sequences += [_open_replay(t, data.seed) for t in data.tracking_replay]
        self.sequences = list(sequences)
        self.pairs: list[tuple[int, int]] = []
        for k, seq in enumerate(self.sequences):
            n = min(len(seq), data.frames_per_sequence)
            self.pairs += [(k, i) for i in range(n - 1)]
        if not self.pairs:
            raise ValueError("no training pairs: every sequence has fewer than two frames")
        self._points: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._cache_frames = cache_frames

    def __len__(self) -> int:
        return len(self.pairs)

    def pair_index(self, position: int, seed: int) -> int:
        n = len(self.pairs)
        epoch, j = divmod(position, n)
        return int(np.random.default_rng([seed, epoch]).permutation(n)[j])

    def points(self, seq_k: int, i: int) -> np.ndarray:
        key = (seq_k, i)
        if key in self._points:
            self._points.move_to_end(key)
            return self._points[key]
        pts = self.sequences[seq_k].frame(i).points_lidar
        self._points[key] = pts
        if len(self._points) > self._cache_frames:
            self._points.popitem(last=False)
        return pts

    def sample(
        self, pair: int, aug: PairAugmentation, *, crop_origin: tuple[int, int] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Normalised layers (C,H,W) of both frames and their occupancy (1,H,W).

        With ``crop_origin`` (row, col) the window [row, row + crop_cells) x [col, col +
        crop_cells) of both frames' grids, so H = W = crop_cells.
        """
        k, i = self.pairs[pair]
        out = []
        second = (
            i + 1,
            aug.yaw_rad + aug.relative_yaw_rad,
            aug.shift_rows + aug.relative_shift_rows,
            aug.shift_cols + aug.relative_shift_cols,
        )
        for idx, yaw, rows, cols in ((i, aug.yaw_rad, aug.shift_rows, aug.shift_cols), second):
            grid = compute_grid(
                rotate_points(self.points(k, idx), yaw), self.spec, config=self.grid_config
            )
            x = shift_grid(normalise_layers(grid), rows, cols)
            if crop_origin is not None:
                r0, c0 = crop_origin
                x = np.ascontiguousarray(x[:, r0 : r0 + self.crop_cells, c0 : c0 + self.crop_cells])
            out.append((x, (x[:1] > 0).astype(np.float32)))
        (x1, o1), (x2, o2) = out
        return x1, x2, o1, o2

    def batch(
        self, step: int, *, batch_size: int, rank: int = 0, world_size: int = 1, seed: int = 0
    ):
        """(g1, g2) (B, C, H, W) and occupancies (B, 1, H, W) of this step and rank."""
        items = []
        for k in range(batch_size):
            position = (step * world_size + rank) * batch_size + k
            rng = np.random.default_rng([seed, position, 1])
            aug = sample_augmentation(rng, self.augment, cell_m=self.spec.cell_m)
            origin = None
            if self.crop_cells is not None:
                h, w = self.spec.shape
                origin = (
                    int(rng.integers(0, h - self.crop_cells + 1)),
                    int(rng.integers(0, w - self.crop_cells + 1)),
                )
            items.append(self.sample(self.pair_index(position, seed), aug, crop_origin=origin))
        return tuple(torch.from_numpy(np.stack(parts)) for parts in zip(*items, strict=False))


def _open_replay(tracking_seq: str, seed: int) -> Sequence:
    """A twin replaying a KITTI tracking sequence (needs the shared tracking labels)."""
    from flowcore.sim.twin import open_replay

    return open_replay(tracking_seq, seed=seed)
