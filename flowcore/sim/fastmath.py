"""Rigid transforms of many points without BLAS.

``points @ R.T`` on (N, 3) arrays goes to a threaded BLAS gemm with k = 3; its threads
spin and, on a loaded 2-core machine, cost 5-20x the work. Three fused column updates are
faster single-threaded and never contend with Embree's own threads.
"""

from __future__ import annotations

import numpy as np


def rotate(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) vectors rotated by a 3x3 ``R``, in float32 for float32 input, else float64."""
    v = np.asarray(v)
    if v.dtype != np.float32:
        v = v.astype(np.float64)
    R = np.asarray(R, dtype=v.dtype)
    out = np.empty((len(v), 3), dtype=v.dtype)
    for i in range(3):
        out[:, i] = v[:, 0] * R[i, 0] + v[:, 1] * R[i, 1] + v[:, 2] * R[i, 2]
    return out


def apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3) points moved by a 4x4 rigid transform (float64)."""
    out = rotate(T[:3, :3], p)
    out += T[:3, 3]
    return out
