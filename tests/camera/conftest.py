"""Shared fixtures of the camera tests: twin 09 at the default camera scale 0.5.

Frame 645 (the pair 645 -> 646) is a turn at a crossing: cars 57 and 1 cross the view,
a cyclist (155) rides behind car 57 and car 56 follows; their flows leave the epipolar
lines of the ego motion by 1-12 px (docs/camera_pipeline.md). Frame 167 is a straight road
with an oncoming car (65) and a car ahead (1), both nearly parallel to the ego.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from flowcore.camera.truth import agent_camera_motions, ego_camera_motion
from flowcore.frame import CameraGT

CROSSING = 645
STRAIGHT = 167


@dataclass(frozen=True)
class TwinPair:
    index: int
    K: np.ndarray
    T_cam: np.ndarray  # true T_cam_2_from_1
    T_cam_from_lidar: np.ndarray
    T_lidar: np.ndarray  # true T_lidar_2_from_1
    gt: CameraGT
    image_1: np.ndarray
    image_2: np.ndarray
    agents: dict


@pytest.fixture(scope="session")
def twin09():
    from flowcore.sim.twin import open_twin

    return open_twin("09")  # camera_scale 0.5, the cache's default (another would rewrite it)


@pytest.fixture(scope="session")
def twin_pair(twin09):
    cache: dict[int, TwinPair] = {}

    def get(i: int) -> TwinPair:
        if i not in cache:
            from flowcore.camera.truth import ego_lidar_motion

            f1, f2 = twin09.frame(i), twin09.frame(i + 1)
            cache[i] = TwinPair(
                index=i,
                K=f1.P2[:3, :3].copy(),
                T_cam=ego_camera_motion(f1, f2),
                T_cam_from_lidar=f1.T_cam2_from_lidar,
                T_lidar=ego_lidar_motion(f1, f2),
                gt=twin09.camera_gt(i),
                image_1=twin09.image(i),
                image_2=twin09.image(i + 1),
                agents=agent_camera_motions(f1.boxes, f2.boxes, f1.T_cam2_from_lidar),
            )
        return cache[i]

    return get
