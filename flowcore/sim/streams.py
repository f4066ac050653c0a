"""Building blocks of the traffic: the agent table being filled, and lane streams.

A stream is a :class:`~flowcore.sim.tracks.LaneGroup` on one stop-free profile; its
members follow each other at headways of a few seconds with occasional gaps.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from flowcore.sim.agents import AgentTable
from flowcore.sim.materials import CAR_PAINTS
from flowcore.sim.profile import Profile, integrate, speed_limit
from flowcore.sim.route import Centreline
from flowcore.sim.tracks import LaneGroup

_VEHICLE = {
    "Car": ((3.8, 4.8), (1.6, 1.85), (1.4, 1.6)),
    "Van": ((4.8, 5.6), (1.9, 2.1), (1.9, 2.4)),
}
_PERSON = {
    "Pedestrian": ((0.6, 0.95), (0.5, 0.75), (1.6, 1.9)),
    "Cyclist": ((1.65, 1.85), (0.55, 0.7), (1.65, 1.85)),
}


class Table:
    """Accumulates members: attributes here, motion laws as groups."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.cls: list[str] = []
        self.size: list[tuple[float, float, float]] = []
        self.paint: list[str] = []
        self.groups = []

    def add(self, classes: list[str]) -> np.ndarray:
        start = len(self.cls)
        for c in classes:
            ranges = {**_VEHICLE, **_PERSON}[c]
            self.size.append(tuple(float(self.rng.uniform(*r)) for r in ranges))
            self.cls.append(c)
            self.paint.append(
                CAR_PAINTS[int(self.rng.integers(len(CAR_PAINTS)))] if c in _VEHICLE else "clothing"
            )
        return np.arange(start, len(self.cls))

    def vehicles(self, n: int, p_van: float = 0.15) -> np.ndarray:
        return self.add(["Van" if self.rng.random() < p_van else "Car" for _ in range(n)])

    def heights(self, index: np.ndarray) -> np.ndarray:
        return np.array([self.size[i][2] for i in index])

    def build(self) -> AgentTable:
        n = len(self.cls)
        return AgentTable(
            track_id=np.arange(n, dtype=np.int64),
            cls=np.array(self.cls, dtype=object),
            size_lwh=np.array(self.size, dtype=np.float64).reshape(n, 3),
            paint=np.array(self.paint, dtype=object),
            groups=tuple(self.groups),
        )


def stream_profile(
    road: Centreline, forward: bool, cruise: float, rng: np.random.Generator
) -> Profile:
    """A stop-free profile along a lane, in the lane's direction (u from its start)."""
    kappa = road.curvature if forward else road.curvature[::-1]
    u = road.s - road.s[0]
    return integrate(u, speed_limit(u, kappa, cruise, rng))


def headways(
    rng: np.random.Generator, lo_hi: tuple[float, float], t_from: float, t_to: float
) -> np.ndarray:
    """Member times of a stream: mostly ``lo_hi`` apart, with an occasional gap of 8-20 s
    (traffic comes in platoons; the gaps are where pedestrians cross)."""
    taus, t = [], t_from
    while t < t_to:
        taus.append(t)
        t += float(rng.uniform(*lo_hi)) + (
            float(rng.uniform(8.0, 20.0)) if rng.random() < 0.2 else 0.0
        )
    return np.array(taus)


def exclusive_samples(road: Centreline, clear_m: float) -> np.ndarray:
    """(M,) bool: samples with no other part of the road (40 m or more away along it) within ``clear_m``."""
    tree = cKDTree(road.xy)
    out = np.ones(len(road.s), dtype=bool)
    for i, near in enumerate(tree.query_ball_point(road.xy, clear_m)):
        out[i] = not (np.abs(road.s[np.asarray(near, dtype=np.int64)] - road.s[i]) > 40.0).any()
    return out


def lane_stream(
    tab: Table,
    road: Centreline,
    lateral: float,
    forward: bool,
    profile: Profile,
    taus: np.ndarray,
    classes: list[str] | None = None,
    allowed: np.ndarray | None = None,
) -> LaneGroup:
    idx = tab.vehicles(len(taus)) if classes is None else tab.add(classes)
    spacing = np.diff(taus, prepend=taus[0] - 10.0)
    amp = np.minimum(0.3, 0.2 * spacing)  # keeps every member behind the one before it
    period = tab.rng.uniform(20.0, 60.0, len(taus))
    g = LaneGroup(
        idx,
        tab.heights(idx),
        road,
        np.full(len(taus), lateral),
        forward,
        profile,
        taus,
        amp,
        period,
        tab.rng.uniform(0, 2 * np.pi, len(taus)),
        np.zeros(len(taus)),
        allowed,
    )
    tab.groups.append(g)
    return g
