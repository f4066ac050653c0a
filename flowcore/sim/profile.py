"""Speed profiles along a road: where a vehicle is at time t, as a pure table lookup.

A profile is computed once in the arc-length domain: a speed limit (cruise speed, slower
in curves so the lateral acceleration stays bounded, zero at stop lines), then the usual
forward pass (bounded acceleration) and backward pass (bounded braking), then time by
integration, with the dwell at each stop inserted as a flat piece. ``s(t)`` is then an
interpolation in the resulting (t, s) knots, so any frame's position is computed alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d

A_LAT_MPS2 = 2.0  # comfortable lateral acceleration in curves
A_ACC_MPS2 = 1.3
A_DEC_MPS2 = 1.8
V_MIN_MPS = 0.5  # a profile without stops never stalls


@dataclass(frozen=True)
class Profile:
    """Monotone position-time knots of one vehicle along a road.

    Attributes:
        t_s: (K,) non-decreasing times, s.
        s_m: (K,) non-decreasing arc lengths, m.
        v_mps: (K,) speeds at the knots; between knots the acceleration is then constant,
            so the speed is continuous (a piecewise-linear s(t) would make it jump at
            every knot). None for recorded profiles: linear between knots.
    """

    t_s: np.ndarray
    s_m: np.ndarray
    v_mps: np.ndarray | None = None

    def s_at(self, t: np.ndarray) -> np.ndarray:
        """Arc length at times ``t`` (any shape); continued at the end speeds outside the table."""
        t = np.asarray(t, dtype=np.float64)
        ts, ss = self.t_s, self.s_m
        k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
        dt = np.maximum(ts[k + 1] - ts[k], 1e-12)
        tau = np.clip(t - ts[k], 0.0, dt)
        if self.v_mps is None:
            s = ss[k] + (ss[k + 1] - ss[k]) * tau / dt
        else:
            v0, v1 = self.v_mps[k], self.v_mps[k + 1]
            s = ss[k] + v0 * tau + 0.5 * (v1 - v0) / dt * tau**2
        v_first = (
            (ss[1] - ss[0]) / max(ts[1] - ts[0], 1e-9) if self.v_mps is None else self.v_mps[0]
        )
        v_last = (
            (ss[-1] - ss[-2]) / max(ts[-1] - ts[-2], 1e-9) if self.v_mps is None else self.v_mps[-1]
        )
        s = np.where(t < ts[0], ss[0] + (t - ts[0]) * v_first, s)
        return np.where(t > ts[-1], ss[-1] + (t - ts[-1]) * v_last, s)

    def t_at(self, s: float) -> float:
        """First time the vehicle reaches arc length ``s``."""
        return float(np.interp(s, self.s_m, self.t_s))


def speed_limit(
    s: np.ndarray,
    curvature: np.ndarray,
    cruise_mps: float,
    rng: np.random.Generator,
    *,
    variation: float = 0.12,
) -> np.ndarray:
    """(M,) speed limit on samples ``s``: cruise with slow random variation, capped in curves."""
    # variation over ~150 m: drivers speed up and slow down without a reason the map shows
    knots = np.arange(s[0], s[-1] + 150.0, 150.0)
    wobble = np.interp(s, knots, rng.uniform(-1.0, 1.0, len(knots)))
    v = cruise_mps * (1.0 + variation * wobble)
    k = np.abs(curvature)
    # look ahead and behind 15 m so the car has slowed before the curve begins
    width = max(1, int(15.0 / max(s[1] - s[0], 1e-6)))
    k = maximum_filter1d(k, size=2 * width + 1, mode="nearest")
    with np.errstate(divide="ignore"):
        v_curve = np.sqrt(A_LAT_MPS2 / np.maximum(k, 1e-9))
    return np.minimum(v, v_curve)


def integrate(
    s: np.ndarray,
    v_limit: np.ndarray,
    *,
    stops: np.ndarray = np.zeros((0, 2)),
    v_start: float | None = None,
    t_start: float = 0.0,
) -> Profile:
    """Time-position knots of a vehicle obeying ``v_limit`` on samples ``s``.

    Args:
        s: (M,) increasing arc lengths.
        v_limit: (M,) speed limit there, m/s.
        stops: (K, 2) stop arc length and dwell time, (m, s).
        v_start: speed at ``s[0]`` (default: the limit there).
        t_start: time at ``s[0]``.
    """
    v = np.maximum(np.asarray(v_limit, dtype=np.float64), V_MIN_MPS)
    stop_idx = np.searchsorted(s, stops[:, 0]) if len(stops) else np.zeros(0, dtype=np.int64)
    stop_idx = np.clip(stop_idx, 1, len(s) - 2)
    v[stop_idx] = 0.0
    if v_start is not None:
        v[0] = min(v[0], v_start)
    ds = np.diff(s)
    for i in range(1, len(v)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * A_ACC_MPS2 * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * A_DEC_MPS2 * ds[i]))
    if v[0] == 0.0 and v[1] == 0.0:
        v[1] = np.sqrt(2 * A_ACC_MPS2 * ds[0])
    # mean speed over each step: exact for constant acceleration
    dt = 2.0 * ds / np.maximum(v[1:] + v[:-1], 1e-9)
    t = t_start + np.concatenate([[0.0], np.cumsum(dt)])
    if not len(stops):
        return Profile(t, s.astype(np.float64), v)
    dwell = np.zeros(len(s))
    np.add.at(dwell, stop_idx, stops[:, 1])
    # a stop sample appears twice: arriving at t and leaving at t + dwell
    t_leave = t + np.cumsum(dwell)
    t_arrive = t_leave - dwell
    order = np.concatenate([np.arange(len(s)), stop_idx])
    times = np.concatenate([t_arrive, t_leave[stop_idx]])
    key = np.lexsort((times, order))
    return Profile(times[key], s[order[key]].astype(np.float64), v[order[key]])
