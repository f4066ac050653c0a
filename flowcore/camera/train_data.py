"""Camera training pairs: (image_2 of frame i, of frame i+1) of twin sequences, cropped.

Which pairs and windows a step sees is a function of (seed, step) only, as for the grid
(:mod:`flowcore.train.data`): sample position p = step * batch_size + k indexes into
epoch p // n's permutation of the n pairs, and the window comes from a generator seeded
with (seed, p). A resumed run therefore sees what an uninterrupted one would.

A window moves the principal point: K_crop = K with (cx, cy) - (c0, r0).

Proxy targets (stage ``proxy``, :mod:`flowcore.camera.train_config`): OpenCV DIS of each
pair in both directions on the whole images, with UnFlow's forward-backward consistency
mask times the border mask as weights (:func:`flowcore.camera.flows.consistent_pair_flow`),
computed on first use and kept as float16 (~0.6 MB a pair at 621 x 188); the window cuts
them as it cuts the images (a flow in pixels does not change under a crop).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq

import numpy as np
import torch
from tqdm import tqdm

from flowcore.camera.train_config import CameraDataConfig
from flowcore.train.data import epoch_pair_index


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
        self._proxy: dict[int, tuple[np.ndarray, ...]] = {}

    def proxy(self, pair: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """DIS flows fw, bw (2, H, W) float16 px and their weights (1, H, W) float16 of a
        pair of whole images (module docstring)."""
        if pair not in self._proxy:
            from flowcore.camera.flows import consistent_pair_flow, dis_flow

            k, i = self.pairs[pair]
            a, b = self.images[k][i], self.images[k][i + 1]
            fw, bw = dis_flow(a, b), dis_flow(b, a)
            w_fw = consistent_pair_flow(fw, bw, "dis").weights
            w_bw = consistent_pair_flow(bw, fw, "dis").weights
            self._proxy[pair] = tuple(
                x.astype(np.float16) for x in (fw, bw, w_fw[None], w_bw[None])
            )
        return self._proxy[pair]

    def __len__(self) -> int:
        return len(self.pairs)

    def pair_index(self, position: int, seed: int) -> int:
        return epoch_pair_index(position, len(self.pairs), seed)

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

    def windows(self, step: int, *, batch_size: int, seed: int = 0) -> list[tuple[int, tuple]]:
        """(pair, (row, col) origin) of each sample of a step (module docstring)."""
        out = []
        for k in range(batch_size):
            position = step * batch_size + k
            pair = self.pair_index(position, seed)
            h, w = self.images[self.pairs[pair][0]][0].shape[:2]
            rng = np.random.default_rng([seed, position, 2])
            origin = (
                int(rng.integers(0, h - self.crop_h + 1)),
                int(rng.integers(0, w - self.crop_w + 1)),
            )
            out.append((pair, origin))
        return out

    def batch(self, step: int, *, batch_size: int, seed: int = 0):
        """image_1, image_2 (B, 3, h, w) float32 in [0, 1] and K (B, 3, 3) float32."""
        items = [self.sample(p, o) for p, o in self.windows(step, batch_size=batch_size, seed=seed)]
        i1, i2, K = (np.stack(parts) for parts in zip(*items, strict=True))
        return torch.from_numpy(i1), torch.from_numpy(i2), torch.from_numpy(K.astype(np.float32))

    def proxy_batch(self, step: int, *, batch_size: int, seed: int = 0):
        """The proxy targets in the windows of :meth:`batch`'s step: fw, bw (B, 2, h, w) px
        and w_fw, w_bw (B, 1, h, w) float32."""
        parts = []
        for pair, (r0, c0) in self.windows(step, batch_size=batch_size, seed=seed):
            win = (slice(None), slice(r0, r0 + self.crop_h), slice(c0, c0 + self.crop_w))
            parts.append([x[win] for x in self.proxy(pair)])
        return tuple(
            torch.from_numpy(np.stack(group).astype(np.float32))
            for group in zip(*parts, strict=True)
        )
