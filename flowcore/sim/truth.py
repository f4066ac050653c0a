"""Per-point ground truth of a rendered scan: what KITTI lacks.

- ``instance_id``: 0 for the static world, track id + 1 for an agent.
- ``velocity_world``: the world velocity of the surface point, from the agent's analytic
  pose (a forward difference over 1 ms: off by half the acceleration times 1 ms).
- ``points_next_lidar``: where the point is at the next frame, in the next lidar frame:
  static points move with the ego only, ``T_next_from_this @ p``; an agent's point rides
  its box from this frame's pose to the next one's. NaN on the sequence's last frame.

Every point is the measured (noisy) one, so ``points_next_lidar`` of a static point equals
the ego motion applied to the point as stored, to float32 rounding.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from flowcore.conventions import invert_se3
from flowcore.frame import FrameGT
from flowcore.sim.agents import Poses, T_map_from_box
from flowcore.sim.fastmath import apply, rotate

if TYPE_CHECKING:
    from flowcore.sim.scenario import Scenario

VELOCITY_STEP_S = 1e-3


def ground_truth(
    scenario: Scenario,
    index: int,
    last: int,
    points: np.ndarray,
    agent: np.ndarray,
    t: float,
    poses: Poses,
) -> FrameGT:
    """Ground truth of frame ``index``'s (N, 4) ``points``; ``agent`` (N,) is each point's agent
    table position (-1 for static), ``poses`` the agents' poses at time ``t``; ``last`` is the
    sequence's last frame."""
    n = len(points)
    instance = np.where(agent >= 0, scenario.agents.track_id[np.maximum(agent, 0)] + 1, 0).astype(
        np.int32
    )
    velocity = np.zeros((n, 3), dtype=np.float32)
    p_lidar = points[:, :3].astype(np.float64)
    T = scenario.T_map_from_lidar[index]
    moving = np.flatnonzero(agent >= 0)
    p_map = apply(T, p_lidar[moving])
    ids = agent[moving]
    T_now_inv = invert_se3(T_map_from_box(poses.centre[ids], poses.yaw[ids]))
    local = np.einsum("kij,kj->ki", T_now_inv[:, :3, :3], p_map) + T_now_inv[:, :3, 3]

    def at(t_abs: float) -> np.ndarray:
        """Where the points' surface spots are at time ``t_abs``, map frame."""
        p = scenario.agents.poses(t_abs, only=ids)
        Tb = T_map_from_box(p.centre[ids], p.yaw[ids])
        return np.einsum("kij,kj->ki", Tb[:, :3, :3], local) + Tb[:, :3, 3]

    if len(moving):
        # forward difference from the pose already at hand: off by a * h / 2 ~ 1 mm/s
        h = VELOCITY_STEP_S
        v_map = (at(t + h) - p_map) / h
        velocity[moving] = rotate(scenario.T_world_from_map[:3, :3], v_map).astype(np.float32)
    if index >= last:
        nxt = np.full((n, 3), np.nan, dtype=np.float32)
    else:
        # from the output poses, as a user of the sequence computes it
        T_wl = scenario.T_world_from_lidar
        T_next_from_this = invert_se3(T_wl[index + 1]) @ T_wl[index]
        nxt64 = apply(T_next_from_this, p_lidar)
        if len(moving):
            T_lidar_next = invert_se3(scenario.T_map_from_lidar[index + 1])
            nxt64[moving] = apply(T_lidar_next, at(scenario.time_s(index + 1)))
        nxt = nxt64.astype(np.float32)
    return FrameGT(instance_id=instance, velocity_world=velocity, points_next_lidar=nxt)
