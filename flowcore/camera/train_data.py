"""Camera training pairs: (image_2 of frame i, of frame i+1) of twin sequences, cropped.

Which pairs and windows a step sees is a function of (seed, step) only, as for the grid
(:mod:`flowcore.train.data`): sample position p = step * batch_size + k indexes into
epoch p // n's permutation of the n pairs, and the window comes from a generator seeded
with (seed, p). A resumed run therefore sees what an uninterrupted one would.

A window moves the principal point: K_crop = K with (cx, cy) - (c0, r0).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq

import numpy as np
import torch
from tqdm import tqdm

from flowcore.camera.train_config import CameraDataConfig


class CameraPairSource:
    """Image pairs of several sequences, all images held in memory (uint8).

    Args:
        data: which sequences, frames, scale and window.
        sequences: objects with ``image(i) -> (H, W, 3) uint8``, ``__len__`` and
            ``calib.P2`` (3 or 4 x 4 projection of the images' scale); default: the twins
            named by ``data`` at ``data.camera_scale`` (rendered and cached on first use).
        progress: a bar while the images are loaded.
    """

    def __init__(
        self, data: CameraDataConfig, *, sequences: Seq | None = None, progress: bool = True
    ):
        if sequences is None:
            from flowcore.sim.twin import open_twin

            sequences = [
                open_twin(s, seed=data.seed, camera_scale=data.camera_scale)
                for s in data.twin_sequences
            ]
        self.crop_h, self.crop_w = (int(v) for v in data.crop_hw)
        self.images: list[list[np.ndarray]] = []
        self.K: list[np.ndarray] = []
        counts = [min(len(s), data.frames_per_sequence) for s in sequences]
        bar = tqdm(
            total=sum(counts), desc="camera images", unit="img", disable=not progress, leave=False
        )
        for seq, n in zip(sequences, counts, strict=True):
            imgs = []
            for i in range(n):
                imgs.append(np.ascontiguousarray(seq.image(i), dtype=np.uint8))
                bar.update(1)
            h, w = imgs[0].shape[:2]
            if h < self.crop_h or w < self.crop_w:
                raise ValueError(
                    f"data.crop_hw {self.crop_h} x {self.crop_w} exceeds the images ({h} x {w})"
                )
            self.images.append(imgs)
            self.K.append(np.asarray(seq.calib.P2, dtype=np.float64)[:3, :3].copy())
        bar.close()
        self.pairs = [(k, i) for k, imgs in enumerate(self.images) for i in range(len(imgs) - 1)]
        if not self.pairs:
            raise ValueError("no training pairs: every sequence has fewer than two frames")

    def __len__(self) -> int:
        return len(self.pairs)

    def pair_index(self, position: int, seed: int) -> int:
        n = len(self.pairs)
        epoch, j = divmod(position, n)
        return int(np.random.default_rng([seed, epoch]).permutation(n)[j])

    def sample(self, pair: int, origin: tuple[int, int]):
        """(3, h, w) float32 images in [0, 1] of both frames in the window at ``origin``
        (row, col) and the window's (3, 3) K."""
        k, i = self.pairs[pair]
        r0, c0 = origin
        win = (slice(r0, r0 + self.crop_h), slice(c0, c0 + self.crop_w))
        out = [
            np.ascontiguousarray(self.images[k][j][win].transpose(2, 0, 1), dtype=np.float32)
            / 255.0
            for j in (i, i + 1)
        ]
        K = self.K[k].copy()
        K[0, 2] -= c0
        K[1, 2] -= r0
        return out[0], out[1], K

    def batch(self, step: int, *, batch_size: int, seed: int = 0):
        """image_1, image_2 (B, 3, h, w) float32 in [0, 1] and K (B, 3, 3) float32."""
        items = []
        for k in range(batch_size):
            position = step * batch_size + k
            pair = self.pair_index(position, seed)
            h, w = self.images[self.pairs[pair][0]][0].shape[:2]
            rng = np.random.default_rng([seed, position, 2])
            origin = (
                int(rng.integers(0, h - self.crop_h + 1)),
                int(rng.integers(0, w - self.crop_w + 1)),
            )
            items.append(self.sample(pair, origin))
        i1, i2, K = (np.stack(parts) for parts in zip(*items, strict=True))
        return torch.from_numpy(i1), torch.from_numpy(i2), torch.from_numpy(K.astype(np.float32))
