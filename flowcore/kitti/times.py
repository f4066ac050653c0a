"""Frame timestamps: KITTI odometry ``times.txt``, one float (seconds) a line."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError
from flowcore.kitti._textio import atomic_write_lines, fmt, numbered_lines, parse_floats


def read_times(path: str | Path) -> np.ndarray:
    """(T,) float64 seconds; DataFormatError naming the line for a bad or decreasing value."""
    p = Path(path)
    times: list[float] = []
    for line, tokens in numbered_lines(p):
        if len(tokens) != 1:
            raise DataFormatError(p, f"expected 1 number, got {len(tokens)}", line=line)
        (t,) = parse_floats(tokens, p, line, what="time")
        if times and t < times[-1]:
            raise DataFormatError(p, f"time {t} s is before the previous {times[-1]} s", line=line)
        times.append(t)
    return np.asarray(times, dtype=np.float64)


def write_times(path: str | Path, times_s: np.ndarray) -> Path:
    """Write (T,) non-decreasing finite seconds, one a line (atomically)."""
    t = np.asarray(times_s, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"times_s must be (T,), got {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("times_s contain NaN or infinite values")
    if len(t) > 1 and (np.diff(t) < 0).any():
        i = int(np.argmax(np.diff(t) < 0)) + 1
        raise ValueError(
            f"times_s must not decrease: times_s[{i}] = {t[i]} < times_s[{i - 1}] = {t[i - 1]}"
        )
    return atomic_write_lines(path, [fmt(v) for v in t])
