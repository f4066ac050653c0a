"""The town plan: the main road the ego drives, the side streets crossing it, the ego's stops.

A procedural main road keeps its heading within +-90 deg of its initial direction, so it
advances monotonically along that direction and cannot cross itself; side streets cross
it at right angles on straight stretches and are cut short where they would come near
another part of the main road.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flowcore.sim.route import Centreline, from_curvature, straight
from flowcore.sim.style import TownStyle

SIDE_STREET_M = 110.0  # length of each arm of a side street, m
CROSSWALK_M = 2.0  # a crosswalk lies this far before a side street's near curb
QUEUE_M = 36.0  # room between the ego's stop and the crosswalk for the cars queued ahead


@dataclass(frozen=True)
class SideStreet:
    """A straight street crossing the main road.

    Attributes:
        s_main: arc length on the main road of the crossing, m.
        line: the street's centre line, from one end through the crossing to the other.
        s_cross: arc length on ``line`` of the crossing, m.
    """

    s_main: float
    line: Centreline
    s_cross: float


@dataclass(frozen=True)
class TownPlan:
    """Roads and the ego's stops.

    Attributes:
        main: the ego's road.
        side_streets: streets crossing it.
        ego_stops: (K, 2) arc length on the main road where the ego stops and for how long, (m, s).
    """

    style: TownStyle
    main: Centreline
    side_streets: tuple[SideStreet, ...]
    ego_stops: np.ndarray

    @property
    def roads(self) -> tuple[Centreline, ...]:
        """Main road first: it wins where road surfaces overlap."""
        return (self.main, *(st.line for st in self.side_streets))


def procedural_main(rng: np.random.Generator, style: TownStyle, length_m: float) -> Centreline:
    """A main road of at least ``length_m`` from straights and turns with curvature ramps."""
    knots_s, knots_k = [0.0], [0.0]
    s, rel_heading = 0.0, 0.0
    start_heading = float(rng.uniform(-np.pi, np.pi))
    while s < length_m:
        s += float(rng.uniform(*style.straight_m))
        knots_s.append(s)
        knots_k.append(0.0)
        if rng.random() < style.p_sharp_turn:
            angle, radius, ramp = np.pi / 2, float(rng.uniform(*style.sharp_radius_m)), 6.0
        else:
            angle = np.radians(rng.uniform(*style.gentle_angle_deg))
            radius, ramp = float(rng.uniform(*style.gentle_radius_m)), 25.0
        signs = [sg for sg in (1.0, -1.0) if abs(rel_heading + sg * angle) <= np.pi / 2 + 1e-9]
        sign = signs[int(rng.integers(len(signs)))]
        rel_heading += sign * angle
        # total turn of a trapezoidal curvature profile is kappa * (ramp + hold)
        ramp = min(ramp, angle * radius)
        hold = angle * radius - ramp
        kappa = sign / radius
        knots_s += [s + ramp, s + ramp + hold, s + 2 * ramp + hold]
        knots_k += [kappa, kappa, 0.0]
        s = knots_s[-1]
    knots_s.append(s + 300.0)  # run-out beyond the last turn
    knots_k.append(0.0)
    return from_curvature(np.array(knots_s), np.array(knots_k), start_heading=start_heading)


def place_side_streets(
    rng: np.random.Generator, style: TownStyle, main: Centreline, s_range: tuple[float, float]
) -> tuple[SideStreet, ...]:
    """Side streets at straight stretches of ``main`` within ``s_range``."""
    tree = cKDTree(main.xy)
    clear = 2 * style.road.outer_m + 12.0
    streets = []
    s = s_range[0] + float(rng.uniform(*style.side_street_m)) * 0.5
    while s < s_range[1]:
        window = (main.s > s - 30.0) & (main.s < s + 30.0)
        if np.abs(main.curvature[window]).max(initial=0.0) < 1.0 / 800.0:
            street = _side_street(main, s, tree, clear)
            if street is not None:
                streets.append(street)
        s += float(rng.uniform(*style.side_street_m))
    return tuple(streets)


def _side_street(main: Centreline, s_main: float, tree: cKDTree, clear: float) -> SideStreet | None:
    xy, z, heading = main.at(np.array([s_main]))
    left = heading[0] + np.pi / 2
    arms = []
    for direction in (left, left + np.pi):
        u = np.arange(0.0, SIDE_STREET_M, 2.0)
        pts = xy[0] + u[:, None] * np.array([np.cos(direction), np.sin(direction)])
        # the arm ends before it comes near a part of the main road other than the crossing
        dist, idx = tree.query(pts)
        foreign = (np.abs(main.s[idx] - s_main) > 40.0) & (dist < clear)
        arms.append(u[np.argmax(foreign)] if foreign.any() else SIDE_STREET_M)
    if max(arms) < 30.0:
        return None
    back, ahead = arms[1], arms[0]
    start = xy[0] - back * np.array([np.cos(left), np.sin(left)])
    line = straight(start, left, back + ahead, float(z[0]))
    return SideStreet(float(s_main), line, float(back))


def crosswalk_s(street: SideStreet, style: TownStyle) -> float:
    """Arc length on the main road of the crosswalk before ``street``."""
    return street.s_main - style.road.outer_m - CROSSWALK_M


def ego_stops(
    rng: np.random.Generator,
    style: TownStyle,
    streets: tuple[SideStreet, ...],
    *,
    driven: tuple[float, float] | None = None,
) -> np.ndarray:
    """(K, 2) stop arc lengths and dwell times: before some of the side streets.

    The ego stops ``QUEUE_M`` before the crosswalk: the cars ahead of it in its lane
    (:mod:`flowcore.sim.traffic`) queue in between, none of them on the crosswalk or in
    the crossing street.

    Args:
        driven: the stretch the ego will drive; a style that stops at all gets at least one
            stop there (KITTI drives have straights, turns and stops).
    """
    stops = []
    for st in streets:
        if rng.random() < style.p_stop_at_side_street:
            s_stop = crosswalk_s(st, style) - QUEUE_M
            stops.append((s_stop, float(rng.uniform(*style.stop_dwell_s))))
    if driven is not None and style.p_stop_at_side_street > 0:
        inside = [st for st in streets if driven[0] < crosswalk_s(st, style) - QUEUE_M < driven[1]]
        if inside and not any(driven[0] < s < driven[1] for s, _ in stops):
            st = inside[len(inside) // 2]
            stops.append(
                (crosswalk_s(st, style) - QUEUE_M, float(rng.uniform(*style.stop_dwell_s)))
            )
    return np.array(sorted(stops), dtype=np.float64).reshape(-1, 2)
