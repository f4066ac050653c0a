"""A small in-memory sequence for training tests: a static world of walls and posts seen
from an ego that drives forward and turns a little. No ground truth, no files."""

from __future__ import annotations

import numpy as np

from flowcore.conventions import invert_se3, se3_from_xyz_rpy, transform_points
from flowcore.frame import Frame, Sequence


class ToySequence(Sequence):
    def __init__(
        self, n_frames: int = 6, *, seed: int = 0, step_m: float = 0.8, yaw_step_deg: float = 1.0
    ):
        rng = np.random.default_rng(seed)
        walls = []
        for side in (-1, 1):  # two facades along the road, 8 m left and right
            x = rng.uniform(-40, 60, 6000)
            walls.append(
                np.stack(
                    [x, side * 8 + rng.normal(0, 0.05, x.size), rng.uniform(-1.7, 2.0, x.size)], 1
                )
            )
        posts = rng.uniform([-30, -7, -1.7], [50, 7, 1.0], (3000, 3))
        posts[:, :2] = np.round(posts[:, :2] / 3.0) * 3.0 + rng.normal(0, 0.1, (3000, 2))
        ground = np.stack(
            [rng.uniform(-30, 60, 8000), rng.uniform(-8, 8, 8000), np.full(8000, -1.73)], 1
        )
        xyz = np.concatenate(walls + [posts, ground])
        self.points_world = np.concatenate([xyz, rng.uniform(0, 1, (len(xyz), 1))], 1).astype(
            np.float32
        )
        self.poses_ = np.stack(
            [
                se3_from_xyz_rpy(i * step_m, 0, 0, 0, 0, np.deg2rad(i * yaw_step_deg))
                for i in range(n_frames)
            ]
        )
        self.name = "toy"

    def __len__(self) -> int:
        return len(self.poses_)

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        pts = transform_points(invert_se3(self.poses_[i]), self.points_world)
        return Frame(
            index=i, points_lidar=pts.astype(np.float32), T_world_from_lidar=self.poses_[i]
        )

    def poses(self) -> np.ndarray:
        return self.poses_.copy()
