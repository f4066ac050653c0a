"""The ego drives like KITTI's car: <= 2.5 m and <= 5 deg between frames, turns and stops."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import LIDAR_HEIGHT_M, invert_se3
from flowcore.sim import build


def _steps(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rel = invert_se3(T[:-1]) @ T[1:]
    trans = np.linalg.norm(rel[:, :3, 3], axis=1)
    cos = np.clip((np.trace(rel[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)
    return trans, np.degrees(np.arccos(cos))


@pytest.mark.parametrize("seq", ["00", "01", "02", "07", "09", "15"])
def test_dynamics_limits_over_the_whole_sequence(seq):
    _, ego = build.procedural_ego_track(seq, 0)
    trans, rot = _steps(ego.T_map_from_lidar)
    assert trans.max() <= 2.5
    assert rot.max() <= 5.0
    # accelerations stay plausible: speed changes by < 0.4 m/s per frame (4 m/s^2)
    assert np.abs(np.diff(trans / 0.1)).max() < 0.4


def test_twin09_has_straights_turns_and_stops():
    plan, ego = build.procedural_ego_track("09", 0)
    trans, rot = _steps(ego.T_map_from_lidar)
    assert (rot < 0.05).mean() > 0.3  # straights
    assert rot.max() > 1.5  # an intersection turn
    assert len(plan.ego_stops) >= 1
    assert (trans < 0.01).sum() >= 20  # at least 2 s standing
    assert trans.max() > 1.0  # and cruising at > 10 m/s somewhere


def test_ego_rides_in_the_right_lane_at_lidar_height():
    plan, ego = build.procedural_ego_track("09", 0)
    xyz = ego.T_map_from_lidar[:, :3, 3]
    s = ego.profile.s_at(np.arange(ego.n_frames) * 0.1)
    xy, z, heading = plan.main.at(s)
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    lateral = np.sum((xyz[:, :2] - xy) * normal, axis=1)
    np.testing.assert_allclose(lateral, -plan.style.road.lane_centre_m, atol=1e-6)
    np.testing.assert_allclose(xyz[:, 2] - z, LIDAR_HEIGHT_M, atol=1e-9)
