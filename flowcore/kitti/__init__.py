"""KITTI odometry, tracking and raw drives: file formats (:mod:`.formats`), sequences, and
the checked camera images of a sequence (:mod:`.images`)."""

from __future__ import annotations

from pathlib import Path

from flowcore.errors import DataFormatError, SequenceNotFoundError
from flowcore.frame import Sequence
from flowcore.kitti._layout import normalise_seq, require_root
from flowcore.kitti._textio import os_errors_as_data_errors
from flowcore.kitti.images import (
    ImageSequence,
    image_size,
    read_image,
    read_image_sequence,
    sequence_images,
)
from flowcore.kitti.odometry import KittiOdometrySequence
from flowcore.kitti.raw import KittiRawSequence, is_raw_drive_id
from flowcore.kitti.tracking import KittiTrackingSequence

__all__ = [
    "ImageSequence",
    "KittiOdometrySequence",
    "KittiRawSequence",
    "KittiTrackingSequence",
    "image_size",
    "open_kitti",
    "read_image",
    "read_image_sequence",
    "sequence_images",
]


def open_kitti(root: str | Path, seq: str | int, *, require_scans: bool = True) -> Sequence:
    """The sequence ``seq`` of a KITTI root in odometry (``sequences/``), tracking
    (``training/``) or raw (``DATE/DATE_drive_NNNN_sync/``, ``seq`` the drive) layout.

    When a root has both odometry and tracking, the layout that has the sequence wins,
    odometry first.

    Args:
        require_scans: refuse a sequence without Velodyne scans (a tracking sequence with
            GPS/IMU and labels only), which no command can run on; False opens it for its
            poses and boxes.

    Raises:
        SequenceNotFoundError: the root is missing or a file, has no such layout, or lacks
            the sequence.
        DataFormatError: the sequence has no scans (with ``require_scans``) or a bad file.
        UnreadableFileError: the root or a folder below it cannot be read.
    """
    r = require_root(root)
    if is_raw_drive_id(str(seq)):
        return KittiRawSequence(r, str(seq))
    with os_errors_as_data_errors(r):  # a folder below the root without permission
        is_odometry = (r / "sequences").is_dir()
        is_tracking = (r / "training").is_dir()
        odometry_has = is_odometry and (r / "sequences" / normalise_seq(seq, width=2)).is_dir()
        tracking_has = (
            is_tracking
            and (r / "training" / "oxts" / f"{normalise_seq(seq, width=4)}.txt").is_file()
        )
    if odometry_has or (is_odometry and not tracking_has):
        return KittiOdometrySequence(r, seq)  # raises, listing the sequences there are
    if is_tracking:
        s = KittiTrackingSequence(r, seq)
        if require_scans and not s.has_scans:
            raise DataFormatError(
                s.scan_dir,
                f"does not exist: tracking sequence {s.name} has GPS/IMU and labels but no "
                "Velodyne scans, and flowviz needs scans (training/velodyne/NNNN/NNNNNN.bin)",
            )
        return s
    raise SequenceNotFoundError(
        f"{r}: not a KITTI root (expected sequences/ for odometry, training/ for tracking, "
        "or DATE/DATE_drive_NNNN_sync/ for a raw drive, whose sequence id is "
        "DATE_drive_NNNN_sync)"
    )
