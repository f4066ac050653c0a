"""Traffic that crosses other traffic: side-street vehicles, walkers, crossing pedestrians.

Each is timed against the main road's vehicles (the ego included), so nobody drives through
anybody: a side-street vehicle waits (its timing shifts by whole seconds) until no main-road
vehicle is near the crossing while it is on the main carriageway; a pedestrian crosses
each half of the road only when that half's lane is free for the time it takes, with a
second to spare, most often in front of the queue the ego waits in; a walker's walk ends
before the mouth of a side street. Walkers may pass through each other (they share the
outer half of the sidewalk).
"""

from __future__ import annotations

import numpy as np

from flowcore.sim.plan import QUEUE_M, TownPlan
from flowcore.sim.profile import Profile
from flowcore.sim.streams import Table, lane_stream, stream_profile
from flowcore.sim.tracks import LaneGroup, StraightGroup, WalkGroup


class MainRoadTraffic:
    """Where every main-road vehicle (and the ego) is, tabulated every ``DT_S`` over the
    sequence, per half of the road: the conflict checks look rows up instead of evaluating
    hundreds of members' laws for every candidate.

    Args:
        lane_groups: the main road's lane groups (their lateral sign tells the half).
        ego_profile: the ego's arc length over time (it drives the right half).
        t_range: (first, last) time to tabulate, s.
    """

    DT_S = 0.2  # a car at 25 m/s moves 5 m between rows; the zones checked are >= 11 m long

    def __init__(
        self, lane_groups: list[LaneGroup], ego_profile: Profile, t_range: tuple[float, float]
    ):
        self.t0 = t_range[0]
        self.t = np.arange(t_range[0], t_range[1] + self.DT_S, self.DT_S)
        self.s = {}
        for side in (-1.0, 1.0):
            cols = [ego_profile.s_at(self.t)[:, None]] if side < 0 else []
            cols += [g.s_at(self.t) for g in lane_groups if np.sign(g.lateral_m[0]) == side]
            self.s[side] = (
                np.concatenate(cols, axis=1).astype(np.float32)
                if cols
                else np.full((len(self.t), 1), np.inf, np.float32)
            )

    def near(self, t_from: float, t_to: float, s: float, clear_m: float, side: float = 0.0) -> bool:
        """Whether a vehicle of ``side`` (0: either) is within ``clear_m`` of arc length ``s``
        at some time in ``[t_from, t_to]``."""
        a = int(np.clip(np.floor((t_from - self.t0) / self.DT_S), 0, len(self.t) - 1))
        b = int(np.clip(np.ceil((t_to - self.t0) / self.DT_S), 0, len(self.t) - 1)) + 1
        sides = (-1.0, 1.0) if side == 0 else (side,)
        return any(bool((np.abs(self.s[sd][a:b] - s) < clear_m).any()) for sd in sides)


def cross_traffic(
    tab: Table, plan: TownPlan, main_traffic: MainRoadTraffic, duration_s: float
) -> None:
    """Vehicles along every side street in both directions, timed around the main road's."""
    rp = plan.style.road
    clear = rp.half_width_m + 3.0  # from entering the main carriageway to leaving it
    for street in plan.side_streets:
        for forward in (True, False):
            prof = stream_profile(street.line, forward, 8.0, tab.rng)
            u_cross = street.s_cross if forward else street.line.s[-1] - street.s_cross
            t_cross = prof.t_at(u_cross)
            v = max(float(np.interp(t_cross, prof.t_s, np.gradient(prof.s_m, prof.t_s))), 2.0)
            # a member delayed by `delay` is at U(t - delay) and at the crossing at t_cross + delay
            delays, delay = [], -t_cross - 5.0
            while delay < duration_s + 5.0:
                delay += float(tab.rng.uniform(*plan.style.cross_traffic_headway_s))
                for _ in range(30):
                    t_arr = t_cross + delay
                    window = (t_arr - clear / v - 0.6, t_arr + clear / v + 0.6)
                    if not main_traffic.near(*window, street.s_main, rp.half_width_m + 5.0):
                        delays.append(delay)
                        break
                    delay += 1.0
            if delays:
                lateral = -rp.lane_centre_m if forward else rp.lane_centre_m
                lane_stream(tab, street.line, lateral, forward, prof, -np.array(delays)[::-1])


def walkers(tab: Table, plan: TownPlan, duration_s: float, allowed: np.ndarray) -> None:
    """Walkers along the outer part of the main road's sidewalks, from door to door."""
    rp, main, rng = plan.style.road, plan.main, tab.rng
    rate = plan.style.walkers_per_100m * main.length_m / 100.0
    n = int(rng.poisson(rate * (duration_s + 80.0) / 70.0))
    if n == 0:
        return
    idx = tab.add(["Pedestrian"] * n)
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    s0 = rng.uniform(main.s[0], main.s[-1], n)
    forward = rng.random(n) < 0.5
    # outer part of the sidewalk (cyclists keep to its inner part), one band per direction
    # so that walkers do not meet head-on
    band = np.where(forward == (side < 0), 0.62, 0.84) + rng.uniform(-0.03, 0.03, n)
    d = side * (rp.half_width_m + rp.sidewalk_m * band)
    speed = rng.uniform(1.0, 1.6, n)
    length = rng.uniform(30.0, 150.0, n)
    t0 = rng.uniform(-80.0, duration_s, n)
    # a walk ends before the mouth of a side street rather than crossing its traffic
    mouths = np.array([s.s_main for s in plan.side_streets])
    for j in range(n):
        if not len(mouths):
            break
        ahead = (mouths - s0[j]) * (1.0 if forward[j] else -1.0)
        if (np.abs(ahead) < rp.outer_m + 1.0).any():
            length[j] = 0.0  # starts in a mouth: no walk
            continue
        ahead = ahead[ahead > 0] - rp.outer_m - 1.0
        if len(ahead):
            length[j] = min(length[j], float(ahead.min()))
    tab.groups.append(
        WalkGroup(
            idx,
            tab.heights(idx),
            main,
            d,
            s0,
            np.where(forward, 1.0, -1.0),
            speed,
            t0,
            length,
            allowed,
        )
    )


def crossing_pedestrians(
    tab: Table,
    plan: TownPlan,
    main_traffic: MainRoadTraffic,
    ego_profile: Profile,
    duration_s: float,
) -> None:
    """Pedestrians crossing the main road, at random places and at the ego's stops."""
    rp, main, rng = plan.style.road, plan.main, tab.rng
    streets = np.array([st.s_main for st in plan.side_streets])
    wanted = []
    n = int(rng.poisson(plan.style.crossings_per_100m * main.length_m / 100.0 * duration_s / 60.0))
    wanted += [(float(rng.uniform(main.s[0] + 50, main.s[-1] - 50)), None) for _ in range(n)]
    for s_stop, dwell in plan.ego_stops:
        if dwell > 6.0:
            # on the crosswalk ahead of the queue the ego waits in (plan.ego_stops)
            t_stop = ego_profile.t_at(s_stop)
            wanted += [(s_stop + QUEUE_M, (t_stop + 0.5, t_stop + dwell - 7.0))] * int(
                rng.integers(1, 4)
            )
    starts, heads, speeds, t0s, zs = [], [], [], [], []
    half = rp.outer_m - 0.4
    for s_c, window in wanted:
        if window is None and len(streets) and np.abs(streets - s_c).min() < 20.0:
            continue
        speed = float(rng.uniform(1.1, 1.6))
        side = 1.0 if rng.random() < 0.5 else -1.0
        for _ in range(10):
            lo, hi = window if window is not None else (-10.0, duration_s)
            if hi <= lo:
                break
            t0 = float(rng.uniform(lo, hi))
            # on each half of the carriageway while crossing it, with a second to spare
            t_mid = t0 + half / speed
            w = rp.half_width_m / speed
            halves = ((t_mid - w, t_mid, side), (t_mid, t_mid + w, -side))
            if not any(main_traffic.near(a - 1.0, b + 1.0, s_c, 5.5, sd) for a, b, sd in halves):
                xy, z, heading = main.offset(np.array([s_c]), np.array([side * half]))
                starts.append(xy[0])
                heads.append(float(heading[0]) - side * np.pi / 2)
                speeds.append(speed)
                t0s.append(t0)
                zs.append(float(z[0]))
                break
    if starts:
        idx = tab.add(["Pedestrian"] * len(starts))
        tab.groups.append(
            StraightGroup(
                idx,
                tab.heights(idx),
                np.array(starts),
                heads,
                speeds,
                t0s,
                np.full(len(starts), 2 * half),
                zs,
            )
        )
