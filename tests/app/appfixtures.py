"""Helpers for the app tests: a small synthetic street and a tiny untrained model.

The sequence is built here (no twin generation): a straight street with two walls, a road
and one car driving along it, the ego moving 1 m per frame with a slight turn. The
pipeline is the real FlowPipeline with an untrained FlowNetC at a quarter of the widths on
a 64 x 64 grid (9.6 m at 0.15 m), so one pair takes a few tens of ms.

The states have no camera network unless a ``camera_checkpoint`` is passed (whatever the
build ships): :func:`make_camera_checkpoint` writes an untrained one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.bootstrap import FROM_CONFIG, build_services
from app.config import CacheLimits, ServeConfig
from app.model_store import ModelOrigin
from app.services import Services
from flowcore.conventions import invert_se3, se3_from_xyz_rpy, transform_points
from flowcore.frame import Boxes, Frame, Sequence
from flowcore.grid.spec import GridSpec
from flowcore.model import ModelConfig
from flowcore.model.flownetc import init_weights
from flowcore.pipeline import FlowPipeline

SMALL_SPEC = GridSpec(extent_m=9.6, cell_m=0.15)
N_FRAMES = 6


class StreetSequence(Sequence):
    """``n`` frames of a synthetic street (world frame: x along the street, z up)."""

    def __init__(
        self, n: int = N_FRAMES, *, name: str = "09", offset_m: float = 0.0, seed: int = 0
    ):
        self.name = name
        self._n = n
        self._offset = offset_m
        rng = np.random.default_rng(seed)
        xs = rng.uniform(-5.0, 5.0 + n, 3000)
        wall = np.c_[xs, np.where(rng.random(3000) < 0.5, -3.5, 3.5), rng.uniform(-1.7, 1.5, 3000)]
        road = np.c_[
            rng.uniform(-5.0, 5.0 + n, 2000), rng.uniform(-3.5, 3.5, 2000), np.full(2000, -1.73)
        ]
        self._static_world = np.r_[wall, road]
        self._car_local = np.c_[
            rng.uniform(-2, 2, 400), rng.uniform(-0.9, 0.9, 400), rng.uniform(-1.6, -0.3, 400)
        ]

    def __len__(self) -> int:
        return self._n

    def pose(self, i: int) -> np.ndarray:
        return se3_from_xyz_rpy(self._offset + 1.0 * i, 0.0, 0.0, 0.0, 0.0, 0.02 * i)

    def car_pose(self, i: int) -> np.ndarray:
        return se3_from_xyz_rpy(self._offset + 2.0 + 1.6 * i, 1.5, 0.0, 0.0, 0.0, 0.0)

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        T_lidar_from_world = invert_se3(self.pose(i))
        car_world = transform_points(self.car_pose(i), self._car_local)
        static = self._static_world.copy()
        static[:, 0] += self._offset
        pts_world = np.r_[static, car_world]
        pts = transform_points(T_lidar_from_world, pts_world)
        intensity = np.linspace(0.1, 0.9, len(pts))[:, None]
        car_centre = transform_points(
            T_lidar_from_world, self.car_pose(i)[:3, 3][None] + [[0, 0, -0.95]]
        )
        boxes = Boxes(
            centre_lidar=car_centre,
            size_lwh=np.array([[4.0, 1.8, 1.3]]),
            yaw_rad=np.array([-0.02 * i]),
            track_id=np.array([7]),
            cls=np.array(["Car"], dtype=object),
        )
        return Frame(
            i, np.c_[pts, intensity].astype(np.float32), self.pose(i), boxes, timestamp_s=0.1 * i
        )

    def poses(self) -> np.ndarray:
        return np.stack([self.pose(i) for i in range(self._n)])


def small_pipeline() -> FlowPipeline:
    """Untrained, with small random flow heads (the default init predicts exactly zero
    flow, which would make every flow view and weight change invisible to the tests)."""
    pipeline = FlowPipeline.untrained(ModelConfig(width_mult=0.25), spec=SMALL_SPEC, seed=0)
    init_weights(pipeline.model, leaky_slope=0.1, head_gain=0.1)
    return pipeline


def make_camera_checkpoint(path: Path) -> Path:
    """An untrained camera checkpoint (CameraTrainConfig's networks) at ``path``; its flow
    heads get small random weights (the default init predicts exactly zero flow, which no
    epipolar geometry fits)."""
    import torch

    from flowcore.camera.backend import MotionBackend
    from flowcore.camera.frontend import build_camera_frontend
    from flowcore.camera.network import save_camera_checkpoint
    from flowcore.camera.train_config import CameraTrainConfig

    cfg = CameraTrainConfig()
    torch.manual_seed(0)
    frontend = build_camera_frontend(cfg.model)
    init_weights(frontend, leaky_slope=0.1, head_gain=0.1)
    return save_camera_checkpoint(path, frontend, cfg.model, MotionBackend(cfg.backend))


def _camera_network(config: ServeConfig):
    """Load the configured camera checkpoint, or no camera network (not the shipped one)."""
    return FROM_CONFIG if config.camera_checkpoint is not None else None


def make_services(
    *,
    cache: CacheLimits | None = None,
    n: int = N_FRAMES,
    checkpoint: Path | None = None,
    save_dir: Path | None = None,
    **config,
) -> Services:
    config = ServeConfig(
        seq="09",
        cache=cache or CacheLimits(max_entries=16, max_mb=256.0),
        save_dir=save_dir,
        **config,
    )
    pipeline = small_pipeline()
    origin = ModelOrigin(checkpoint, untrained=checkpoint is None)
    return build_services(
        config,
        pipeline=pipeline,
        origin=origin,
        opener=lambda seq, root: StreetSequence(n, name=seq),
        camera_network=_camera_network(config),
    )


class ImagesOnly(Sequence):
    """A sequence with camera images but no camera ground truth (as KITTI): twin frames
    through a wrapper that hides ``camera_gt``."""

    def __init__(self, twin: Sequence):
        self.name = twin.name
        self._twin = twin
        self.calib = twin.calib

    def __len__(self) -> int:
        return len(self._twin)

    def frame(self, index: int) -> Frame:
        return self._twin.frame(index)

    def poses(self) -> np.ndarray:
        return self._twin.poses()


def make_twin_services(
    *, with_truth: bool = True, camera_checkpoint: Path | None = None
) -> Services:
    """The app on twin 09 (camera images at scale 0.5) with the small untrained pipeline;
    ``with_truth=False`` serves its images without camera ground truth;
    ``camera_checkpoint`` gives the server that camera network (else it has none)."""
    from flowcore.sim.twin import open_twin

    twin = open_twin("09")
    seq = twin if with_truth else ImagesOnly(twin)
    config = ServeConfig(
        seq="09",
        cache=CacheLimits(max_entries=8, max_mb=256.0),
        camera_checkpoint=camera_checkpoint,
    )
    return build_services(
        config,
        pipeline=small_pipeline(),
        origin=ModelOrigin(None, untrained=True),
        opener=lambda s, root: seq,
        camera_network=_camera_network(config),
    )
