"""Motion laws of the agents, each a :class:`~flowcore.sim.agents.Group` evaluated for all
its members and many times at once.

- :class:`LaneGroup`: vehicles along a lane of a road, all following one speed profile
  ``U`` shifted in time and space, ``u_k(t) = U(t + tau_k(t)) + g_k``. Members of a group
  never collide (the one ahead is ``g_k - g_{k+1}`` or more ahead) and queue at the
  profile's stops. The ego's own profile makes the cars ahead of and behind the ego;
  a stop-free profile makes the oncoming stream.
- :class:`WalkGroup`: constant speed along a road for a while (walkers on sidewalks).
- :class:`StraightGroup`: constant speed along a straight segment, alive while on it
  (pedestrians crossing the road).
- :class:`ReplayGroup`: poses interpolated between the labelled frames of a recording.
"""

from __future__ import annotations

import numpy as np

from flowcore.sim.agents import Group, Poses, wrap_angle
from flowcore.sim.profile import Profile
from flowcore.sim.route import Centreline


def _allowed(road: Centreline, allowed: np.ndarray | None, s: np.ndarray) -> np.ndarray:
    """Whether arc lengths ``s`` lie where the road may carry agents (see LaneGroup)."""
    if allowed is None:
        return np.ones(np.shape(s), dtype=bool)
    return np.interp(s, road.s, allowed.astype(np.float64)) > 0.5


def _on_road(
    road: Centreline, s: np.ndarray, lateral: np.ndarray, height: np.ndarray, backward
) -> tuple[np.ndarray, np.ndarray]:
    xy, z, heading = road.offset(s, lateral)
    yaw = np.where(backward, heading + np.pi, heading)
    return np.concatenate([xy, (z + height / 2)[..., None]], axis=-1), wrap_angle(yaw)


class LaneGroup(Group):
    """Vehicles in one lane of ``road``.

    Args:
        road: the road.
        lateral_m: (M,) offset of each member from the centre line (left positive).
        forward: True when the lane runs towards increasing arc length.
        profile: position ``u`` along the lane direction over time (u = s forward, u =
            road end - s backward).
        tau_s, tau_amp_s, tau_period_s, tau_phase: (M,) the time shift
            ``tau + amp sin(2 pi t / period + phase)``; ``amp * 2 pi / period`` stays below 0.5
            so that no member ever moves backwards.
        gap_m: (M,) the space shift g.
        allowed: (len(road.s),) bool, where members may exist: a recorded route that passes
            the same place twice would otherwise put two streams on one lane.
    """

    def __init__(
        self,
        index,
        height_m,
        road: Centreline,
        lateral_m,
        forward: bool,
        profile: Profile,
        tau_s,
        tau_amp_s,
        tau_period_s,
        tau_phase,
        gap_m,
        allowed: np.ndarray | None = None,
    ):
        self.index, self.height_m = np.asarray(index), np.asarray(height_m, dtype=np.float64)
        self.road, self.lateral_m, self.forward, self.profile = (
            road,
            np.asarray(lateral_m, dtype=np.float64),
            forward,
            profile,
        )
        self.tau = np.asarray(tau_s, dtype=np.float64)
        self.amp = np.asarray(tau_amp_s, dtype=np.float64)
        self.period = np.asarray(tau_period_s, dtype=np.float64)
        self.phase = np.asarray(tau_phase, dtype=np.float64)
        self.gap = np.asarray(gap_m, dtype=np.float64)
        self.allowed = allowed

    def s_at(self, t: np.ndarray) -> np.ndarray:
        """(T, M) arc length of every member at times ``t`` (T,)."""
        t = np.asarray(t, dtype=np.float64).reshape(-1, 1)
        shift = self.tau + self.amp * np.sin(2 * np.pi * t / self.period + self.phase)
        u = self.profile.s_at(t + shift) + self.gap
        return u if self.forward else self.road.s[-1] - u

    def poses(self, t: np.ndarray) -> Poses:
        s = self.s_at(t)
        centre, yaw = _on_road(self.road, s, self.lateral_m, self.height_m, not self.forward)
        alive = (
            (s > self.road.s[0] + 3.0)
            & (s < self.road.s[-1] - 3.0)
            & _allowed(self.road, self.allowed, s)
        )
        return Poses(centre, yaw, alive)


class WalkGroup(Group):
    """Constant speed along a road at a fixed lateral offset, for a limited distance.

    Args:
        road: the road whose curve the walk follows.
        lateral_m, s_start, direction (+1 / -1), speed_mps, t_start_s, length_m: (M,) each.
        allowed: as for :class:`LaneGroup`.
    """

    def __init__(
        self,
        index,
        height_m,
        road: Centreline,
        lateral_m,
        s_start,
        direction,
        speed_mps,
        t_start_s,
        length_m,
        allowed: np.ndarray | None = None,
    ):
        self.index, self.height_m, self.road = (
            np.asarray(index),
            np.asarray(height_m, dtype=np.float64),
            road,
        )
        self.lateral_m = np.asarray(lateral_m, dtype=np.float64)
        self.s0, self.dir = (
            np.asarray(s_start, dtype=np.float64),
            np.asarray(direction, dtype=np.float64),
        )
        self.speed, self.t0 = (
            np.asarray(speed_mps, dtype=np.float64),
            np.asarray(t_start_s, dtype=np.float64),
        )
        self.length = np.asarray(length_m, dtype=np.float64)
        self.allowed = allowed

    def poses(self, t: np.ndarray) -> Poses:
        walked = self.speed * (np.asarray(t, dtype=np.float64).reshape(-1, 1) - self.t0)
        s = self.s0 + self.dir * walked
        centre, yaw = _on_road(self.road, s, self.lateral_m, self.height_m, self.dir < 0)
        on_road = (
            (s > self.road.s[0] + 3.0)
            & (s < self.road.s[-1] - 3.0)
            & _allowed(self.road, self.allowed, s)
        )
        return Poses(centre, yaw, on_road & (walked >= 0) & (walked <= self.length))


class StraightGroup(Group):
    """Constant-speed walks along straight segments.

    Args:
        start_xy: (M, 2) where each member starts, map frame.
        heading: (M,) direction of travel, rad.
        speed_mps: (M,).
        t_start_s: (M,) when it is at ``start_xy``.
        length_m: (M,) how far it goes before it disappears.
        ground_z: (M,) road height of the segment.
    """

    def __init__(
        self, index, height_m, start_xy, heading, speed_mps, t_start_s, length_m, ground_z
    ):
        self.index, self.height_m = np.asarray(index), np.asarray(height_m, dtype=np.float64)
        self.start = np.asarray(start_xy, dtype=np.float64).reshape(-1, 2)
        self.heading = np.asarray(heading, dtype=np.float64)
        self.speed = np.asarray(speed_mps, dtype=np.float64)
        self.t0 = np.asarray(t_start_s, dtype=np.float64)
        self.length = np.asarray(length_m, dtype=np.float64)
        self.z = np.asarray(ground_z, dtype=np.float64)

    def poses(self, t: np.ndarray) -> Poses:
        u = self.speed * (np.asarray(t, dtype=np.float64).reshape(-1, 1) - self.t0)
        d = np.column_stack([np.cos(self.heading), np.sin(self.heading)])
        xy = self.start + u[..., None] * d
        z = np.broadcast_to(self.z + self.height_m / 2, u.shape)
        yaw = np.broadcast_to(wrap_angle(self.heading), u.shape)
        return Poses(
            np.concatenate([xy, z[..., None]], axis=-1), yaw, (u >= 0) & (u <= self.length)
        )


class ReplayGroup(Group):
    """Recorded tracks, linearly interpolated (heading along the shorter arc) between labels.

    Outside its labelled frames a track keeps moving at its first or last velocity (and is
    not alive). Args: frames, list of (K_m,) increasing labelled frames per member;
    centres, list of (K_m, 3) box centres, map frame; yaws, list of (K_m,); dt_s per frame.
    """

    def __init__(self, index, height_m, frames, centres, yaws, dt_s: float):
        self.index, self.height_m = np.asarray(index), np.asarray(height_m, dtype=np.float64)
        self.t = [np.asarray(f, dtype=np.float64) * dt_s for f in frames]
        self.c = [np.asarray(c, dtype=np.float64).reshape(-1, 3) for c in centres]
        self.y = [np.unwrap(np.asarray(y, dtype=np.float64)) for y in yaws]

    def poses(self, t: np.ndarray) -> Poses:
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        cols_c, cols_y, cols_a = [], [], []
        for tk, ck, yk in zip(self.t, self.c, self.y, strict=True):
            c = np.stack([np.interp(t, tk, ck[:, j]) for j in range(3)], axis=-1)
            if len(tk) > 1:
                v0 = (ck[1] - ck[0]) / (tk[1] - tk[0])
                v1 = (ck[-1] - ck[-2]) / (tk[-1] - tk[-2])
                c = np.where((t < tk[0])[:, None], ck[0] + (t - tk[0])[:, None] * v0, c)
                c = np.where((t > tk[-1])[:, None], ck[-1] + (t - tk[-1])[:, None] * v1, c)
            cols_c.append(c)
            cols_y.append(np.interp(t, tk, yk))
            cols_a.append((t >= tk[0] - 1e-6) & (t <= tk[-1] + 1e-6))
        return Poses(
            np.stack(cols_c, axis=1), wrap_angle(np.stack(cols_y, axis=1)), np.stack(cols_a, axis=1)
        )
