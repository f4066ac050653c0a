"""KITTI file formats in one import: scans, poses, calibration, times, labels, GPS/IMU.

Each format lives in its own small module; this one re-exports the public readers and
writers. Readers raise :class:`~flowcore.errors.DataFormatError` naming the path and line;
writers validate their input (``ValueError``) and write atomically (temp file + rename).
"""

from __future__ import annotations

from flowcore.kitti.boxes import boxes_to_labels, labels_to_boxes
from flowcore.kitti.calib import (
    OdometryCalib,
    T_cam_from_rectcam0,
    TrackingCalib,
    nearest_rigid,
    read_calib,
    read_odometry_calib,
    read_tracking_calib,
    write_odometry_calib,
    write_tracking_calib,
)
from flowcore.kitti.labels import (
    KITTI_CLASSES,
    TrackingLabels,
    empty_labels,
    read_tracking_labels,
    write_tracking_labels,
)
from flowcore.kitti.oxts import oxts_to_poses, read_oxts
from flowcore.kitti.poses import read_poses, read_poses_indexed, write_poses, write_poses_tum
from flowcore.kitti.times import read_times, write_times
from flowcore.kitti.velodyne import read_velodyne_bin, write_velodyne_bin

__all__ = [
    "KITTI_CLASSES",
    "OdometryCalib",
    "T_cam_from_rectcam0",
    "TrackingCalib",
    "TrackingLabels",
    "boxes_to_labels",
    "empty_labels",
    "labels_to_boxes",
    "nearest_rigid",
    "oxts_to_poses",
    "read_calib",
    "read_odometry_calib",
    "read_oxts",
    "read_poses",
    "read_poses_indexed",
    "read_times",
    "read_tracking_calib",
    "read_tracking_labels",
    "read_velodyne_bin",
    "write_odometry_calib",
    "write_poses",
    "write_poses_tum",
    "write_times",
    "write_tracking_calib",
    "write_tracking_labels",
    "write_velodyne_bin",
]
