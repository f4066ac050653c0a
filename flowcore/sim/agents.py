"""Moving agents: their table, their poses, and the interface of a motion law.

Every agent belongs to one :class:`Group` whose members share a motion law (the laws are
in :mod:`flowcore.sim.tracks`); a member's pose at time t is its box centre and heading
in the map frame, a pure function of t, so any frame's agents are computed alone. ``alive``
says whether the agent exists at that time (outside that it still has a pose, used for the
next-frame ground truth of a point seen just before the agent leaves).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Poses:
    """Poses at one time (M, ...) or at T times (T, M, ...).

    Attributes: centre (..., 3) map frame, m; yaw (...) rad; alive (...) bool.
    """

    centre: np.ndarray
    yaw: np.ndarray
    alive: np.ndarray


class Group(ABC):
    """Members ``index`` (positions in the agent table) share one motion law."""

    index: np.ndarray
    height_m: np.ndarray  # (M,) box heights, so the centre sits h/2 above the ground

    @abstractmethod
    def poses(self, t: np.ndarray) -> Poses:
        """Poses at times ``t`` (T,): arrays (T, M, ...)."""


@dataclass(frozen=True)
class AgentTable:
    """All agents of a twin: static attributes by table position, and the groups moving them.

    Attributes:
        track_id: (A,) int64 (instance id in the ground truth = track id + 1).
        cls: (A,) KITTI class names.
        size_lwh: (A, 3) box size, m.
        paint: (A,) material name of the body (vehicles) or clothing.
        groups: the motion laws; every table position belongs to exactly one group.
    """

    track_id: np.ndarray
    cls: np.ndarray
    size_lwh: np.ndarray
    paint: np.ndarray
    groups: tuple[Group, ...]

    def __len__(self) -> int:
        return len(self.track_id)

    def poses(self, t: float | np.ndarray, only: np.ndarray | None = None) -> Poses:
        """Poses of every agent (table order) at a time (arrays (A, ...)) or times (T, A, ...).

        Args:
            only: table positions that are needed; groups without any are skipped, their
                members left at the origin and not alive.
        """
        scalar = np.ndim(t) == 0
        times = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n, k = len(self), len(times)
        centre, yaw, alive = np.zeros((k, n, 3)), np.zeros((k, n)), np.zeros((k, n), dtype=bool)
        need = None
        if only is not None:
            need = np.zeros(n, dtype=bool)
            need[np.asarray(only, dtype=np.int64)] = True
        for g in self.groups:
            if need is not None and not need[g.index].any():
                continue
            p = g.poses(times)
            centre[:, g.index], yaw[:, g.index], alive[:, g.index] = p.centre, p.yaw, p.alive
        if scalar:
            return Poses(centre[0], yaw[0], alive[0])
        return Poses(centre, yaw, alive)


def T_map_from_box(centre: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(K, 3) centres and (K,) yaws -> (K, 4, 4) box-frame-to-map transforms (boxes stay upright)."""
    k = len(yaw)
    T = np.zeros((k, 4, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, :3, 3] = centre
    return T


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def box_corners(centre: np.ndarray, yaw: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(K, 8, 3) corners of upright boxes (centre (K, 3), yaw (K,), size l w h (K, 3)); 0-3 at the bottom."""
    sx = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * 0.5
    sy = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * 0.5
    sz = np.array([-1, -1, -1, -1, 1, 1, 1, 1]) * 0.5
    lx, ly, lz = size[:, :1] * sx, size[:, 1:2] * sy, size[:, 2:3] * sz
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([c * lx - s * ly, s * lx + c * ly, lz], axis=-1) + centre[:, None, :]
