"""Camera images of a KITTI sequence, checked against each other and the calibration.

Odometry keeps the left colour camera in ``sequences/NN/image_2/NNNNNN.png``, tracking in
``training/image_02/NNNN/NNNNNN.png``. Every frame of one sequence has the same size
(1241 x 376 or 1242 x 375 px, depending on the drive), and the principal point of the
rectified projection ``P2`` (``P2[0, 2], P2[1, 2]``) lies inside it: images that disagree
with each other or with the calibration belong to another drive or were resized, and any
projection of the lidar into them would land in the wrong place. This module refuses them
with a :class:`~flowcore.errors.DataFormatError` naming the file.

Sizes are read from the PNG headers only (PIL opens lazily), so checking a sequence of a
few thousand frames costs a fraction of a second; pixels are decoded by :meth:`read`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError
from flowcore.kitti._layout import numbered_files
from flowcore.kitti._textio import os_errors_as_data_errors, require_file, unreadable

# Larger images are refused before decoding (KITTI's are 0.47 Mpx): a bounded decode.
MAX_IMAGE_PIXELS = 50_000_000


def _open(path: Path):
    """PIL image of ``path`` with only its header read."""
    from PIL import Image, UnidentifiedImageError  # here: reading poses must not pay for PIL

    p = require_file(path)
    try:
        im = Image.open(p)
    except UnidentifiedImageError:
        raise DataFormatError(p, "is not an image PIL can read") from None
    except OSError as exc:  # permissions, an I/O error
        raise unreadable(p, exc) from None
    w, h = im.size
    if w * h > MAX_IMAGE_PIXELS:
        im.close()
        raise DataFormatError(
            p, f"image is {w} x {h} px, more than the limit of {MAX_IMAGE_PIXELS:,} pixels"
        )
    return im


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) in px from the image header.

    Raises:
        DataFormatError: missing, not a regular file, not an image, or too large.
        UnreadableFileError: the file cannot be read.
    """
    with _open(Path(path)) as im:
        return im.size


def read_image(path: str | Path, *, expect_size_wh: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB pixels of an image file.

    Raises:
        DataFormatError: as :func:`image_size`; a truncated or corrupt file; a size other
            than ``expect_size_wh``.
    """
    p = Path(path)
    with _open(p) as im:
        if expect_size_wh is not None and tuple(im.size) != tuple(expect_size_wh):
            raise DataFormatError(p, f"image is {_wh(im.size)} px, expected {_wh(expect_size_wh)}")
        try:
            rgb = np.asarray(im.convert("RGB"))
        except (OSError, ValueError, SyntaxError) as exc:  # PIL's "image file is truncated"
            raise DataFormatError(p, f"image is truncated or corrupt ({exc})") from None
    return rgb


def principal_point_problem(P2: np.ndarray, size_wh: tuple[int, int]) -> str | None:
    """Why ``P2``'s principal point is not inside a ``size_wh`` image, or None."""
    P = np.asarray(P2, dtype=np.float64)
    if P.shape != (3, 4):
        return f"P2 must be 3 x 4, got {P.shape}"
    cx, cy = float(P[0, 2]), float(P[1, 2])
    w, h = size_wh
    if not (0.0 <= cx < w and 0.0 <= cy < h):
        return (
            f"P2 principal point (cx {cx:.1f}, cy {cy:.1f}) px lies outside the {_wh(size_wh)} px "
            "images (calibration and images of different cameras or resolutions?)"
        )
    return None


def _wh(size_wh) -> str:
    return f"{int(size_wh[0])} x {int(size_wh[1])}"


@dataclass(frozen=True)
class ImageSequence:
    """The images of one sequence, all of size ``size_wh``.

    Attributes:
        folder: the image folder.
        paths: frame i -> its PNG.
        size_wh: (width, height) px shared by every frame.
        P2: (3, 4) rectified projection checked against the size, or None.
    """

    folder: Path
    paths: tuple[Path, ...]
    size_wh: tuple[int, int]
    P2: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.paths)

    def read(self, index: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame ``index`` (its size checked again on decoding)."""
        if not 0 <= index < len(self.paths):
            raise IndexError(f"frame {index} out of range 0..{len(self.paths) - 1}")
        return read_image(self.paths[index], expect_size_wh=self.size_wh)


def read_image_sequence(
    folder: str | Path,
    *,
    P2: np.ndarray | None = None,
    calib_path: str | Path | None = None,
    n_frames: int | None = None,
    suffix: str = ".png",
) -> ImageSequence:
    """The numbered images ``000000.png, 000001.png, ...`` of ``folder``, checked.

    Args:
        P2: the sequence's rectified projection of camera 2; its principal point must lie
            inside the images.
        calib_path: the file ``P2`` came from (named in the message when it disagrees).
        n_frames: the number of frames the images must cover (the scans), if known.

    Raises:
        DataFormatError: no images, a gap in the numbering, a count other than
            ``n_frames``, an image whose size differs from frame 0's (naming it), an
            unreadable or corrupt header, or ``P2`` disagreeing with the size.
        UnreadableFileError: the folder or an image cannot be read.
    """
    d = Path(folder)
    with os_errors_as_data_errors(d):
        if not d.is_dir():
            raise DataFormatError(d, "does not exist or is not a folder (no camera images)")
        paths = numbered_files(d, suffix, width=6)
    if not paths:
        raise DataFormatError(d, f"holds no {suffix} images")
    if n_frames is not None and len(paths) != n_frames:
        raise DataFormatError(d, f"has {len(paths)} images for {n_frames} frames")
    size = image_size(paths[0])
    for p in paths[1:]:
        other = image_size(p)
        if other != size:
            raise DataFormatError(
                p,
                f"image is {_wh(other)} px but {paths[0].name} is {_wh(size)} px "
                "(all frames of a sequence share one size)",
            )
    if P2 is not None:
        problem = principal_point_problem(P2, size)
        if problem:
            raise DataFormatError(calib_path if calib_path is not None else d, f"{problem} of {d}")
    return ImageSequence(
        d, tuple(paths), size, None if P2 is None else np.asarray(P2, dtype=np.float64).copy()
    )


def sequence_images(seq) -> ImageSequence:
    """The checked camera-2 images of a :class:`KittiOdometrySequence` or
    :class:`KittiTrackingSequence`: one per scan, one size, ``P2`` consistent with it."""
    from flowcore.kitti.odometry import KittiOdometrySequence

    if isinstance(seq, KittiOdometrySequence):
        calib_path = seq.seq_dir / "calib.txt"
    else:  # tracking: ROOT/SPLIT/image_02/NNNN -> ROOT/SPLIT/calib/NNNN.txt
        calib_path = seq.image_dir.parent.parent / "calib" / f"{seq.name}.txt"
    return read_image_sequence(
        seq.image_dir, P2=seq.calib.P2, calib_path=calib_path, n_frames=len(seq)
    )
