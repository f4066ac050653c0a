"""The data every source yields: frames with points, pose, boxes and optional extras.

KITTI odometry, KITTI tracking and the synthetic twin are three sources of the same
:class:`Sequence`; everything downstream (grid maps, the pipeline, the app) sees only this.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field, fields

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


class _MadeWhenRead:
    """The value ``make()`` gives, made when one of its fields is first read (once,
    whichever thread reads first), standing in for it: a subclass of its dataclass whose
    fields read through (:func:`_read_through`). A pickled copy is the plain value."""

    def __init__(self, make: Callable[[], object]):  # not the dataclass's: nothing made yet
        object.__setattr__(self, "_make", make)
        object.__setattr__(self, "_made", None)
        object.__setattr__(self, "_lock", threading.Lock())

    def made(self):
        """The value, made now if not yet."""
        with self._lock:
            if self._made is None:
                object.__setattr__(self, "_made", self._make())
                object.__setattr__(self, "_make", None)
            return self._made

    @property
    def is_made(self) -> bool:
        return self._made is not None

    def __repr__(self) -> str:
        made = self.made()
        return f"{type(self).__name__}{repr(made)[len(type(made).__name__) :]}"

    def __reduce__(self):
        made = self.made()
        return (type(made), tuple(getattr(made, f.name) for f in fields(made)))


def _read_through(cls: type) -> type:
    """Give ``cls`` (a :class:`_MadeWhenRead` subclass of a dataclass) one property per field
    of the dataclass, reading the made value's."""
    for f in fields(cls):
        setattr(cls, f.name, property(lambda self, name=f.name: getattr(self.made(), name)))
    return cls


@_read_through
class LazyBoxes(_MadeWhenRead, Boxes):
    """:class:`Boxes` made by ``make()`` when first read. The twin computes its agents' boxes
    from their tracks, some milliseconds a frame that nothing before the first image needs
    (the grid, the network and the flow image read only the scan)."""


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


@_read_through
class LazyFrameGT(_MadeWhenRead, FrameGT):
    """:class:`FrameGT` made by ``make()`` when first read: the twin reads its cached ground
    truth (about 1.7x the scan's bytes) only when a metric asks for it, not for the first
    image."""


# eq=False: fields are arrays, whose == is elementwise
@dataclass(frozen=True, eq=False)
class CameraGT:
    """Per-pixel ground truth of a camera image and the next one (the twin provides it).

    Pixel (row r, column c) is the ray through the pixel centre, at continuous image
    coordinates (u, v) = (c, r), as KITTI's ``P2`` projects.

    Attributes:
        depth: (H, W) float32 metres along the optical axis (camera z) of the surface seen;
            ``inf`` for sky (no surface within the renderer's range).
        flow: (2, H, W) float32 optical flow to the next frame in pixels, channel 0 along
            columns (du), channel 1 along rows (dv): where the surface point seen at the
            pixel centre projects in the next image, minus the pixel centre. Sky pixels
            (points at infinity) move by the ego rotation only. NaN where unknown: the
            sequence's last frame, or the point is behind the next camera.
        visible_next: (H, W) uint8, 1 = the point is visible in the next image (its flow is
            known, it projects inside the image and nothing lies between it and the next
            camera), 0 = occluded or out of view.
        moving_mask: (H, W) uint8, 1 = static, 0 = moving (an agent surface point whose
            world speed exceeds 0.3 m/s, as the grid ground truth decides).
        instance_id: (H, W) int32, 0 = static world and sky, k > 0 = agent k (= its track
            id + 1), as :attr:`FrameGT.instance_id`.
    """

    depth: np.ndarray
    flow: np.ndarray
    visible_next: np.ndarray
    moving_mask: np.ndarray
    instance_id: np.ndarray


@dataclass(frozen=True)
class Frame:
    """One time step of a sequence.

    Attributes:
        index: frame number within the sequence.
        points_lidar: (N, 4) float32 x, y, z, intensity (0..1) in the lidar frame.
        T_world_from_lidar: (4, 4) float64 pose, or None where the source has no poses
            (KITTI odometry 11-21 or a user's own drive: see :attr:`Sequence.has_poses`).
            Only ground truth and metrics need it; the grid, the network and the app's
            views do not.
        boxes: labelled boxes in the lidar frame (may be empty; the twin's are a
            :class:`LazyBoxes`, made when first read).
        timestamp_s: seconds since the sequence start.
        image: (H, W, 3) uint8 RGB left colour camera image, if a reader loaded one (the
            twin leaves it None and makes it on demand: use :attr:`image_2`).
        P2: (3, 4) float64 KITTI projection matrix of the left colour camera, if any. As in
            KITTI it projects points given in the RECTIFIED CAMERA 0 frame (its 4th column
            holds camera 2's baseline).
        T_cam2_from_lidar: (4, 4) float64, if an image is present or can be made: into
            camera 2's own frame (baseline applied); project such points with ``P2[:, :3]``,
            not ``P2``.
        gt: ground truth (twin only).
        image_source: how to make the image when it is not loaded (the twin renders or reads
            it on first use); read it through :attr:`image_2`.
    """

    index: int
    points_lidar: np.ndarray
    T_world_from_lidar: np.ndarray | None
    boxes: Boxes = field(default_factory=Boxes.empty)
    timestamp_s: float = 0.0
    image: np.ndarray | None = None
    P2: np.ndarray | None = None
    T_cam2_from_lidar: np.ndarray | None = None
    gt: FrameGT | None = None
    image_source: Callable[[], np.ndarray] | None = field(default=None, repr=False, compare=False)

    @property
    def image_2(self) -> np.ndarray | None:
        """(H, W, 3) uint8 RGB of the left colour camera, loaded on first access.

        ``image`` when a reader loaded it already (KITTI), else made by ``image_source``
        (the twin renders it, or reads it from its cache, only when this is read), else
        None. ``P2`` and ``T_cam2_from_lidar`` describe it.
        """
        if self.image is not None or self.image_source is None:
            return self.image
        return self.image_source()


class Sequence(ABC):
    """Frames by index. Subclasses read KITTI odometry, KITTI tracking or the twin."""

    name: str

    @abstractmethod
    def __len__(self) -> int: ...

    @abstractmethod
    def frame(self, index: int) -> Frame:
        """Frame ``index`` (0-based); raises IndexError outside [0, len)."""

    @property
    def has_poses(self) -> bool:
        """False where the source has no poses: :meth:`poses` then raises a FlowvizError
        saying why, and every frame's ``T_world_from_lidar`` is None."""
        return True

    def poses(self) -> np.ndarray:
        """(T, 4, 4) T_world_from_lidar of every frame (override when cheaper than loading scans)."""
        return np.stack([self.frame(i).T_world_from_lidar for i in range(len(self))])

    def _check_index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or not (0 <= index < len(self)):
            raise IndexError(
                f"frame {index} out of range for sequence {self.name!r} with {len(self)} frames"
            )
        return int(index)
