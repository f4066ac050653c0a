"""KITTI odometry sequences: ``ROOT/sequences/NN/{velodyne,image_2,calib.txt,times.txt}``
and ``ROOT/poses/NN.txt``.

The world is KITTI's: camera 0 of frame 0. ``T_world_from_lidar = pose @ Tr`` with the pose
``T_world_from_cam0`` from poses/NN.txt and ``Tr = T_cam0_from_lidar`` from calib.txt.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowcore.conventions import FRAME_DT_S
from flowcore.errors import DataFormatError
from flowcore.frame import Frame, Sequence
from flowcore.kitti._layout import (
    normalise_seq,
    numbered_files,
    read_rgb_image,
    require_root,
    require_sequence_dir,
    subfolders,
)
from flowcore.kitti._textio import os_errors_as_data_errors
from flowcore.kitti.calib import read_odometry_calib
from flowcore.kitti.poses import read_poses
from flowcore.kitti.times import read_times
from flowcore.kitti.velodyne import read_velodyne_bin


class KittiOdometrySequence(Sequence):
    """Frames of KITTI odometry sequence ``seq`` under ``root``.

    Scans and calib.txt are required; times.txt is optional (frames are then 0.1 s apart),
    and so are images (a frame without ``image_2/NNNNNN.png`` has no image, P2 or
    T_cam2_from_lidar). poses/NN.txt is optional because KITTI ships ground truth only for
    sequences 00-10: without it, :meth:`poses` raises DataFormatError naming the missing
    file, :attr:`has_poses` is False and frames have ``T_world_from_lidar`` None (scans,
    images and calibration are read as usual: only metrics and ground truth need poses).

    Raises:
        SequenceNotFoundError: ``root`` is missing or a file, or the sequence does not exist
            (the message lists the sequences there are).
        DataFormatError: a malformed or inconsistent file, or a gap in the scan numbers.
    """

    def __init__(self, root: str | Path, seq: str | int):
        self.root = require_root(root)
        self.name = normalise_seq(seq, width=2)
        # a folder below the root without permission: one-line message, not a traceback
        with os_errors_as_data_errors(self.root / "sequences" / self.name):
            self._open()

    def _open(self) -> None:
        seqs = self.root / "sequences"
        self.seq_dir = require_sequence_dir(seqs / self.name, self.name, available=subfolders(seqs))
        velodyne = self.seq_dir / "velodyne"
        if not velodyne.is_dir():
            raise DataFormatError(velodyne, "does not exist (KITTI odometry scans go there)")
        self.scan_paths = numbered_files(velodyne, ".bin", width=6)
        if not self.scan_paths:
            raise DataFormatError(velodyne, "holds no .bin scans")
        n = len(self.scan_paths)
        self.calib = read_odometry_calib(self.seq_dir / "calib.txt")
        times_path = self.seq_dir / "times.txt"
        if times_path.exists():
            self.times_s = read_times(times_path)
            if len(self.times_s) != n:
                raise DataFormatError(times_path, f"has {len(self.times_s)} lines for {n} scans")
        else:
            self.times_s = np.arange(n) * FRAME_DT_S
        self.poses_path = self.root / "poses" / f"{self.name}.txt"
        self._T_world_from_lidar = None
        if self.poses_path.exists():
            T_world_from_cam0 = read_poses(self.poses_path)
            if len(T_world_from_cam0) != n:
                raise DataFormatError(
                    self.poses_path, f"has {len(T_world_from_cam0)} poses for {n} scans"
                )
            self._T_world_from_lidar = T_world_from_cam0 @ self.calib.T_cam0_from_lidar
        self.image_dir = self.seq_dir / "image_2"

    def __len__(self) -> int:
        return len(self.scan_paths)

    @property
    def has_poses(self) -> bool:
        return self._T_world_from_lidar is not None

    def poses(self) -> np.ndarray:
        """(T, 4, 4) T_world_from_lidar, world = camera 0 of frame 0."""
        return self._poses().copy()

    def _poses(self) -> np.ndarray:
        if self._T_world_from_lidar is None:
            raise DataFormatError(
                self.poses_path,
                "does not exist (KITTI has ground-truth poses for sequences 00-10 only)",
            )
        return self._T_world_from_lidar

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        T_world_from_lidar = None if not self.has_poses else self._poses()[i].copy()
        image_path = self.image_dir / f"{i:06d}.png"
        with os_errors_as_data_errors(image_path):
            has_image = image_path.is_file()
        return Frame(
            index=i,
            points_lidar=read_velodyne_bin(self.scan_paths[i]),
            T_world_from_lidar=T_world_from_lidar,
            timestamp_s=float(self.times_s[i]),
            image=read_rgb_image(image_path) if has_image else None,
            P2=self.calib.P2.copy() if has_image else None,
            T_cam2_from_lidar=self.calib.T_cam2_from_lidar if has_image else None,
        )
