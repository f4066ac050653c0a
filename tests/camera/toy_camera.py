"""A tiny in-memory camera sequence for training tests: a smooth random texture seen by a
camera that pans, so that frame i+1 is frame i shifted by ``shift_px`` columns:
image_{i+1}(u, v) = image_i(u - shift_px, v), i.e. flow_2_from_1 = (+shift_px, 0) px."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter


@dataclass(frozen=True)
class ToyCalib:
    P2: np.ndarray


class ToyCameraSequence:
    def __init__(self, n_frames: int = 4, *, h: int = 72, w: int = 144, shift_px: int = 3):
        rng = np.random.default_rng(0)
        wide = w + shift_px * n_frames
        tex = np.stack([gaussian_filter(rng.uniform(0, 255, (h, wide)), 1.5) for _ in range(3)], -1)
        tex = (tex - tex.min()) / (np.ptp(tex) + 1e-9) * 255.0
        self.texture = tex.astype(np.uint8)
        self.n, self.w, self.shift = n_frames, w, shift_px
        K = np.array([[100.0, 0, w / 2, 0], [0, 100.0, h / 2, 0], [0, 0, 1, 0]])
        self.calib = ToyCalib(K)

    def __len__(self) -> int:
        return self.n

    def image(self, i: int) -> np.ndarray:
        start = self.shift * (self.n - i)
        return np.ascontiguousarray(self.texture[:, start : start + self.w])
