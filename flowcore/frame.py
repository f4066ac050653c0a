"""The data every source yields: frames with points, pose, boxes and optional extras.

KITTI odometry, KITTI tracking and the synthetic twin are three sources of the same
:class:`Sequence`; everything downstream (grid maps, the pipeline, the app) sees only this.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Boxes:
    """K 3D boxes in the lidar frame.

    Attributes:
        centre_lidar: (K, 3) float64 box centre (the middle of the box, not its bottom face), m.
        size_lwh: (K, 3) float64 length (along the box x axis), width, height, m.
        yaw_rad: (K,) float64 heading of the box x axis about lidar z, counter-clockwise from x.
        track_id: (K,) int64 track id (-1 for DontCare).
        cls: (K,) str class names as in KITTI ("Car", "Van", "Cyclist", "Pedestrian", ...).
    """

    centre_lidar: np.ndarray
    size_lwh: np.ndarray
    yaw_rad: np.ndarray
    track_id: np.ndarray
    cls: np.ndarray

    def __post_init__(self) -> None:
        k = len(self.yaw_rad)
        for name, arr, shape in (
            ("centre_lidar", self.centre_lidar, (k, 3)),
            ("size_lwh", self.size_lwh, (k, 3)),
            ("track_id", self.track_id, (k,)),
            ("cls", self.cls, (k,)),
        ):
            if np.shape(arr) != shape:
                raise ValueError(f"Boxes.{name} has shape {np.shape(arr)}, expected {shape}")

    def __len__(self) -> int:
        return len(self.yaw_rad)

    @staticmethod
    def empty() -> Boxes:
        return Boxes(
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            np.zeros(0),
            np.zeros(0, np.int64),
            np.zeros(0, dtype=object),
        )

    def select(self, keep: np.ndarray) -> Boxes:
        return Boxes(
            self.centre_lidar[keep],
            self.size_lwh[keep],
            self.yaw_rad[keep],
            self.track_id[keep],
            self.cls[keep],
        )


@dataclass(frozen=True)
class FrameGT:
    """Ground truth that KITTI lacks (the synthetic twin provides it).

    Attributes:
        instance_id: (N,) int32 per point; 0 = static world, k > 0 = agent k (= its track id + 1).
        velocity_world: (N, 3) float32 per-point velocity in the world frame, m/s.
        points_next_lidar: (N, 3) float32 where each surface point is at the next frame,
            expressed in the next frame's lidar frame (NaN for the last frame). Scene flow
            of point i from this frame to the next is ``points_next_lidar[i] - T_next_from_this p_i``
            in the next frame, or, in the grid, the cell of ``points_next_lidar`` minus the cell of p_i.
    """

    instance_id: np.ndarray
    velocity_world: np.ndarray
    points_next_lidar: np.ndarray


@dataclass(frozen=True)
class Frame:
    """One time step of a sequence.

    Attributes:
        index: frame number within the sequence.
        points_lidar: (N, 4) float32 x, y, z, intensity (0..1) in the lidar frame.
        T_world_from_lidar: (4, 4) float64 pose.
        boxes: labelled boxes in the lidar frame (may be empty).
        timestamp_s: seconds since the sequence start.
        image: (H, W, 3) uint8 RGB left colour camera image, if any.
        P2: (3, 4) float64 KITTI projection matrix of the left colour camera, if any. As in
            KITTI it projects points given in the RECTIFIED CAMERA 0 frame (its 4th column
            holds camera 2's baseline).
        T_cam2_from_lidar: (4, 4) float64, if an image is present: into camera 2's own frame
            (baseline applied); project such points with ``P2[:, :3]``, not ``P2``.
        gt: ground truth (twin only).
    """

    index: int
    points_lidar: np.ndarray
    T_world_from_lidar: np.ndarray
    boxes: Boxes = field(default_factory=Boxes.empty)
    timestamp_s: float = 0.0
    image: np.ndarray | None = None
    P2: np.ndarray | None = None
    T_cam2_from_lidar: np.ndarray | None = None
    gt: FrameGT | None = None


class Sequence(ABC):
    """Frames by index. Subclasses read KITTI odometry, KITTI tracking or the twin."""

    name: str

    @abstractmethod
    def __len__(self) -> int: ...

    @abstractmethod
    def frame(self, index: int) -> Frame:
        """Frame ``index`` (0-based); raises IndexError outside [0, len)."""

    def poses(self) -> np.ndarray:
        """(T, 4, 4) T_world_from_lidar of every frame (override when cheaper than loading scans)."""
        return np.stack([self.frame(i).T_world_from_lidar for i in range(len(self))])

    def _check_index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or not (0 <= index < len(self)):
            raise IndexError(
                f"frame {index} out of range for sequence {self.name!r} with {len(self)} frames"
            )
        return int(index)
