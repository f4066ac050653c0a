"""KITTI odometry and tracking: file formats (:mod:`.formats`), sequences, and the checked
camera images of a sequence (:mod:`.images`)."""

from __future__ import annotations

from pathlib import Path

from flowcore.errors import SequenceNotFoundError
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
from flowcore.kitti.tracking import KittiTrackingSequence

__all__ = [
    "ImageSequence",
    "KittiOdometrySequence",
    "KittiTrackingSequence",
    "image_size",
    "open_kitti",
    "read_image",
    "read_image_sequence",
    "sequence_images",
]


def open_kitti(root: str | Path, seq: str | int) -> Sequence:
    """The sequence ``seq`` of a KITTI root in odometry (``sequences/``) or tracking
    (``training/``) layout.

    When a root has both, the layout that has the sequence wins, odometry first.

    Raises:
        SequenceNotFoundError: the root is missing or a file, has neither layout, or lacks
            the sequence.
        UnreadableFileError: the root or a folder below it cannot be read.
    """
    r = require_root(root)
    with os_errors_as_data_errors(r):  # a folder below the root without permission
        is_odometry = (r / "sequences").is_dir()
        is_tracking = (r / "training").is_dir()
        odometry_has = is_odometry and (r / "sequences" / normalise_seq(seq, width=2)).is_dir()
        tracking_has = (
            is_tracking
            and (r / "training" / "oxts" / f"{normalise_seq(seq, width=4)}.txt").is_file()
        )
    if odometry_has:
        return KittiOdometrySequence(r, seq)
    if tracking_has:
        return KittiTrackingSequence(r, seq)
    if is_odometry:
        return KittiOdometrySequence(r, seq)  # raises, listing the sequences there are
    if is_tracking:
        return KittiTrackingSequence(r, seq)
    raise SequenceNotFoundError(
        f"{r}: not a KITTI root (expected sequences/ for odometry or training/ for tracking)"
    )
