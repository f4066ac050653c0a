"""Who moves in a procedural twin: cars and vans in both directions, cross traffic in the
side streets, cyclists, walkers and pedestrians crossing the road.

- Ahead of and behind the ego, in its lane, a few cars follow the ego's own profile
  shifted in time and space (see :class:`~flowcore.sim.tracks.LaneGroup`): they slow in the
  same turns and queue at the same stops, and never touch the ego.
- The oncoming lane carries a stream on a stop-free profile, one member every 2-6 s
  with an occasional gap.
- Side streets carry cross traffic; each crossing vehicle's timing is shifted until no
  vehicle of the main road is near the crossing while it is on the main carriageway.
- Cyclists ride the road side of the sidewalks (with the traffic on their side), walkers
  walk its outer part from door to door, and pedestrians cross the road where and when
  no vehicle is within a few metres, most of them in front of the ego while it waits.
"""

from __future__ import annotations

import numpy as np

from flowcore.sim.agents import AgentTable
from flowcore.sim.crossings import MainRoadTraffic, cross_traffic, crossing_pedestrians, walkers
from flowcore.sim.plan import QUEUE_M, TownPlan
from flowcore.sim.profile import Profile
from flowcore.sim.streams import Table, exclusive_samples, headways, lane_stream, stream_profile
from flowcore.sim.tracks import LaneGroup


def make_traffic(
    plan: TownPlan, ego_profile: Profile, duration_s: float, rng: np.random.Generator
) -> AgentTable:
    """Every agent of a procedural (or recorded-path) twin over ``[0, duration_s]``."""
    st, rp, main = plan.style, plan.style.road, plan.main
    tab = Table(rng)
    lane = rp.lane_centre_m
    # where a recorded route passes a place twice, only the ego is on it
    allowed = exclusive_samples(main, 2 * rp.outer_m)
    # the ego's lane: leaders ahead (tau > 0, gap > 0) and followers behind
    lane_groups: list[LaneGroup] = []
    for sign, n in ((1.0, st.n_leaders), (-1.0, st.n_followers)):
        k = np.arange(n)
        tau = sign * (rng.uniform(0.9, 1.6, n) + 3.5 * k)
        gap = sign * (9.5 + 9.0 * k + rng.uniform(0.0, 3.0, n))
        # the queue ahead of a stopped ego must end before the crosswalk (see plan.QUEUE_M)
        keep = (sign < 0) | (gap + 3.0 < QUEUE_M - 1.0)
        n, tau, gap = int(keep.sum()), tau[keep], gap[keep]
        idx = tab.vehicles(n)
        g = LaneGroup(
            idx,
            tab.heights(idx),
            main,
            np.full(n, -lane),
            True,
            ego_profile,
            tau,
            np.full(n, 0.3),
            rng.uniform(25.0, 60.0, n),
            rng.uniform(0, 2 * np.pi, n),
            gap,
            allowed,
        )
        tab.groups.append(g)
        lane_groups.append(g)
    # the oncoming stream: members pass the whole road while the sequence runs
    onc = stream_profile(main, False, st.traffic_cruise_mps, rng)
    t_road = float(onc.t_s[-1])
    taus = headways(rng, st.oncoming_headway_s, -duration_s - 20.0, t_road + 20.0)
    lane_groups.append(lane_stream(tab, main, lane, False, onc, taus, allowed=allowed))
    # cyclists with the traffic on each side's sidewalk edge
    for forward in (True, False):
        prof = stream_profile(main, forward, 4.5, rng)
        taus = headways(
            rng, st.cyclist_headway_s, -duration_s - float(prof.t_s[-1]), float(prof.t_s[-1])
        )
        d = (rp.half_width_m + 0.5) * (-1.0 if forward else 1.0)
        if len(taus):
            lane_groups.append(
                lane_stream(tab, main, d, forward, prof, taus, ["Cyclist"] * len(taus), allowed)
            )
    main_traffic = MainRoadTraffic(lane_groups, ego_profile, (-30.0, duration_s + 30.0))
    cross_traffic(tab, plan, main_traffic, duration_s)
    walkers(tab, plan, duration_s, allowed)
    crossing_pedestrians(tab, plan, main_traffic, ego_profile, duration_s)
    return tab.build()
