"""KITTI tracking sequences: ``ROOT/training/{velodyne/NNNN, image_02/NNNN, label_02,
calib, oxts}``.

Poses come from GPS/IMU: ``T_world_from_lidar = T_world_from_imu @ inv(T_velo_from_imu)``,
re-expressed so that the lidar of frame 0 is the world origin. Boxes come from label_02
(DontCare dropped), converted into the lidar frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowcore.conventions import FRAME_DT_S, invert_se3
from flowcore.errors import DataFormatError, SequenceNotFoundError
from flowcore.frame import Boxes, Frame, Sequence
from flowcore.kitti._layout import (
    normalise_seq,
    not_found_message,
    numbered_files,
    read_rgb_image,
    require_root,
)
from flowcore.kitti._textio import os_errors_as_data_errors
from flowcore.kitti.boxes import labels_to_boxes
from flowcore.kitti.calib import nearest_rigid, read_tracking_calib
from flowcore.kitti.labels import TrackingLabels, empty_labels, read_tracking_labels
from flowcore.kitti.oxts import oxts_to_poses, read_oxts
from flowcore.kitti.velodyne import read_velodyne_bin


class KittiTrackingSequence(Sequence):
    """Frames of KITTI tracking sequence ``seq`` (e.g. ``"0000"``) of ``root/split``.

    oxts/NNNN.txt (one line per frame: the sequence length) and calib/NNNN.txt are
    required. Scans, images and labels are optional, so that a sequence with labels and
    GPS/IMU only still gives :meth:`poses` and :meth:`boxes`; :meth:`frame` then raises
    DataFormatError naming the missing scan (and :func:`flowcore.kitti.open_kitti`, which
    the commands and the app open through, refuses such a sequence at once). Frames are 0.1 s apart (tracking has no times).

    Raises:
        SequenceNotFoundError: ``root`` is missing or a file, or there is no oxts file of the
            sequence (the message lists the sequences there are).
        DataFormatError: a malformed file, scans or labels that do not match the oxts length.
    """

    def __init__(self, root: str | Path, seq: str | int, *, split: str = "training"):
        self.root = require_root(root)
        self.name = normalise_seq(seq, width=4)
        # a folder below the root without permission: one-line message, not a traceback
        with os_errors_as_data_errors(self.root / split):
            self._open(self.root / split)

    def _open(self, base: Path) -> None:
        oxts_path = base / "oxts" / f"{self.name}.txt"
        if not oxts_path.is_file():
            available = [p.stem for p in (base / "oxts").glob("*.txt")]
            raise SequenceNotFoundError(not_found_message(oxts_path, self.name, available))
        self.calib = read_tracking_calib(base / "calib" / f"{self.name}.txt")
        T_world_from_imu = oxts_to_poses(read_oxts(oxts_path))
        n = len(T_world_from_imu)
        T_world_from_lidar = T_world_from_imu @ invert_se3(
            nearest_rigid(self.calib.T_velo_from_imu)
        )
        self._T_world_from_lidar = invert_se3(T_world_from_lidar[0]) @ T_world_from_lidar

        self.scan_dir = base / "velodyne" / self.name
        self.scan_paths: list[Path] | None = None
        if self.scan_dir.is_dir():
            self.scan_paths = numbered_files(self.scan_dir, ".bin", width=6)
            if len(self.scan_paths) != n:
                raise DataFormatError(
                    self.scan_dir,
                    f"has {len(self.scan_paths)} scans but {oxts_path} has {n} frames",
                )
        self.image_dir = base / "image_02" / self.name

        label_path = base / "label_02" / f"{self.name}.txt"
        self.labels: TrackingLabels = (
            read_tracking_labels(label_path) if label_path.exists() else empty_labels()
        )
        if len(self.labels) and self.labels.frame.max() >= n:
            raise DataFormatError(
                label_path,
                f"labels frame {int(self.labels.frame.max())} but {oxts_path} has {n} frames",
            )
        self._boxes = labels_to_boxes(self.labels, np.linalg.inv(self.calib.T_rectcam_from_velo))
        self._box_frame = self.labels.frame[self.labels.type != "DontCare"]

    def __len__(self) -> int:
        return len(self._T_world_from_lidar)

    @property
    def has_scans(self) -> bool:
        return self.scan_paths is not None

    def poses(self) -> np.ndarray:
        """(T, 4, 4) T_world_from_lidar, world = lidar of frame 0."""
        return self._T_world_from_lidar.copy()

    def boxes(self, index: int) -> Boxes:
        """Labelled boxes (no DontCare) of frame ``index`` in its lidar frame."""
        i = self._check_index(index)
        return self._boxes.select(self._box_frame == i)

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        if self.scan_paths is None:
            raise DataFormatError(
                self.scan_dir / f"{i:06d}.bin",
                "does not exist (this tracking sequence has labels and poses but no Velodyne scans)",
            )
        image_path = self.image_dir / f"{i:06d}.png"
        with os_errors_as_data_errors(image_path):
            has_image = image_path.is_file()
        return Frame(
            index=i,
            points_lidar=read_velodyne_bin(self.scan_paths[i]),
            T_world_from_lidar=self._T_world_from_lidar[i].copy(),
            boxes=self.boxes(i),
            timestamp_s=i * FRAME_DT_S,
            image=read_rgb_image(image_path) if has_image else None,
            P2=self.calib.P2.copy() if has_image else None,
            T_cam2_from_lidar=self.calib.T_cam2_from_lidar if has_image else None,
        )
