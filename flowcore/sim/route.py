"""Road centre lines of the twin's town: the ego's route and the side streets.

The map frame is the twin's internal frame: x, y horizontal, z up, metres; the road surface
at a centre-line sample is at height ``z`` and the road is flat across its width. A
procedural route is defined by its curvature profile (straights, 90-degree turns at
intersections with clothoid-like ramps, gentle curves), so its heading and yaw rate are
continuous; a route from a recorded path (KITTI poses or GPS/IMU) is that path smoothed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

SAMPLE_M = 0.5  # centre-line sample spacing


@dataclass(frozen=True)
class Centreline:
    """A road centre line sampled densely.

    Attributes:
        s: (M,) float64 arc length, increasing, m.
        xy: (M, 2) float64 map position, m.
        z: (M,) float64 road surface height, m.
        heading: (M,) float64 unwrapped direction of travel, rad.
        curvature: (M,) float64 d heading / ds, 1/m (positive turns left).
    """

    s: np.ndarray
    xy: np.ndarray
    z: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.s[-1] - self.s[0])

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(...) arc lengths -> (..., 2) xy, (...) z, (...) heading.

        Linear between samples; beyond the ends xy continues along the end segments while z
        and heading hold. One binary search serves all four quantities.
        """
        s = np.asarray(s, dtype=np.float64)
        k = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        s0, s1 = self.s[k], self.s[k + 1]
        f = (s - s0) / (s1 - s0)  # outside [0, 1] beyond the ends: linear continuation
        fc = np.clip(f, 0.0, 1.0)
        xy = self.xy[k] + f[..., None] * (self.xy[k + 1] - self.xy[k])
        z = self.z[k] + fc * (self.z[k + 1] - self.z[k])
        heading = self.heading[k] + fc * (self.heading[k + 1] - self.heading[k])
        return xy, z, heading

    def offset(self, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points at lateral offset ``d`` (left positive) of arc lengths ``s``: xy, z, heading."""
        xy, z, heading = self.at(s)
        normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
        return xy + np.asarray(d, dtype=np.float64)[..., None] * normal, z, heading

    def curvature_at(self, s: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(s, dtype=np.float64), self.s, self.curvature)


def from_curvature(
    knots_s: np.ndarray,
    knots_kappa: np.ndarray,
    *,
    start_xy: tuple[float, float] = (0.0, 0.0),
    start_heading: float = 0.0,
    z: float = 0.0,
) -> Centreline:
    """Integrate a piecewise-linear curvature profile (knots in arc length) into a flat line."""
    s = np.arange(0.0, float(knots_s[-1]) + SAMPLE_M / 2, SAMPLE_M)
    kappa = np.interp(s, knots_s, knots_kappa)
    heading = start_heading + np.concatenate(
        [[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * SAMPLE_M)]
    )
    mid = 0.5 * (heading[1:] + heading[:-1])  # midpoint rule: exact on arcs to O(ds^3)
    step = SAMPLE_M * np.stack([np.cos(mid), np.sin(mid)], axis=-1)
    xy = np.asarray(start_xy, dtype=np.float64) + np.concatenate(
        [np.zeros((1, 2)), np.cumsum(step, axis=0)]
    )
    return Centreline(s, xy, np.full(len(s), float(z)), heading, kappa)


def straight(start_xy: np.ndarray, heading: float, length_m: float, z: float) -> Centreline:
    """A straight line (a side street)."""
    return from_curvature(
        np.array([0.0, length_m]), np.zeros(2), start_xy=tuple(start_xy), start_heading=heading, z=z
    )


def from_path(
    xyz: np.ndarray, *, lateral_m: float, extend_m: float = 200.0
) -> tuple[Centreline, np.ndarray]:
    """Centre line of a road driven along ``xyz`` in the lane ``lateral_m`` off the centre.

    The path is resampled by arc length (stops collapse), smoothed (GPS/odometry jitter
    would make the curbs wiggle), continued straight by ``extend_m`` at both ends (the
    sensor sees 120 m ahead of the first and last pose) and shifted by ``-lateral_m``.

    Args:
        xyz: (T, 3) sensor positions in the map frame with z already on the road surface.
        lateral_m: the lane's offset from the centre line (right lane: negative).

    Returns:
        The centre line and (T,) the arc length of each path point's foot on it.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    seg = np.linalg.norm(np.diff(xyz[:, :2], axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    if along[-1] < 1.0:
        raise ValueError(f"path of {len(xyz)} poses moves {along[-1]:.2f} m; a route needs >= 1 m")
    keep = np.concatenate([[True], np.diff(along) > 1e-6])
    u = np.arange(0.0, along[-1] + 1e-9, SAMPLE_M)
    pts = np.stack([np.interp(u, along[keep], xyz[keep, k]) for k in range(3)], axis=-1)
    pts = gaussian_filter1d(pts, sigma=3.0, axis=0, mode="nearest")  # sigma 1.5 m
    d = np.gradient(pts[:, :2], axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    n_ext = int(extend_m / SAMPLE_M)
    ext = np.arange(1, n_ext + 1) * SAMPLE_M
    h0, h1 = heading[0], heading[-1]
    head = pts[0, :2] - ext[::-1, None] * np.array([np.cos(h0), np.sin(h0)])
    tail = pts[-1, :2] + ext[:, None] * np.array([np.cos(h1), np.sin(h1)])
    xy = np.concatenate([head, pts[:, :2], tail])
    z = np.concatenate([np.full(n_ext, pts[0, 2]), pts[:, 2], np.full(n_ext, pts[-1, 2])])
    heading = np.concatenate([np.full(n_ext, h0), heading, np.full(n_ext, h1)])
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
    xy = xy - lateral_m * normal
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    ok = np.concatenate([[True], np.diff(s) > 1e-3])  # an offset inside a tight turn can fold
    s, xy, z, heading = s[ok], xy[ok], z[ok], heading[ok]
    kappa = gaussian_filter1d(np.gradient(heading, s), sigma=2.0, mode="nearest")
    line = Centreline(s, xy, z, heading, kappa)
    # foot of each path point: its resampled index, shifted by the extension, mapped through `ok`
    idx_full = n_ext + along / SAMPLE_M
    s_full = np.interp(np.arange(len(ok)), np.flatnonzero(ok), s)
    return line, np.interp(idx_full, np.arange(len(ok)), s_full)
