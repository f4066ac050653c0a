"""The ego vehicle: its lidar pose at every frame and its progress along the main road.

A procedural ego drives the right lane of the main road (KITTI is right-hand traffic) with
the speed profile of :mod:`flowcore.sim.profile`: cruise speed with slow variation, slower
in turns so the lateral acceleration stays under 2 m/s^2, and the plan's stops. At 10 Hz
that bounds the step between frames by about 1.5 m in towns and 2.3 m on the highway
twin, and the turn per frame by about 3 deg (KITTI: at most 2.5 m and 5 deg). A recorded
ego (KITTI poses, GPS/IMU) keeps its poses exactly; its progress is the arc length of
its path's foot on the road built along it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.conventions import FRAME_DT_S, LIDAR_HEIGHT_M
from flowcore.sim.plan import TownPlan
from flowcore.sim.profile import Profile, integrate, speed_limit


@dataclass(frozen=True)
class EgoTrack:
    """Attributes: T_map_from_lidar (T, 4, 4); profile: main-road arc length over time."""

    T_map_from_lidar: np.ndarray
    profile: Profile

    @property
    def n_frames(self) -> int:
        return len(self.T_map_from_lidar)


def ego_profile(plan: TownPlan, rng: np.random.Generator) -> Profile:
    """The procedural ego's speed profile along the main road."""
    main = plan.main
    v = speed_limit(main.s, main.curvature, plan.style.ego_cruise_mps, rng)
    return integrate(main.s, v, stops=plan.ego_stops, t_start=0.0)


def procedural_ego(plan: TownPlan, profile: Profile, n_frames: int, *, start_s: float) -> EgoTrack:
    """Lidar poses of a procedural ego starting at arc length ``start_s`` of the main road."""
    t0 = profile.t_at(start_s)
    shifted = Profile(profile.t_s - t0, profile.s_m, profile.v_mps)
    s = shifted.s_at(np.arange(n_frames) * FRAME_DT_S)
    xy, z, heading = plan.main.offset(s, np.full(n_frames, -plan.style.road.lane_centre_m))
    T = np.zeros((n_frames, 4, 4))
    c, sn = np.cos(heading), np.sin(heading)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -sn, sn, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, :3, 3] = np.column_stack([xy, z + LIDAR_HEIGHT_M])
    return EgoTrack(T, shifted)


def recorded_ego(T_map_from_lidar: np.ndarray, foot_s: np.ndarray) -> EgoTrack:
    """A recorded ego: poses as given, progress = the running maximum of the path's foot."""
    t = np.arange(len(foot_s)) * FRAME_DT_S
    return EgoTrack(
        np.asarray(T_map_from_lidar, dtype=np.float64), Profile(t, np.maximum.accumulate(foot_s))
    )
