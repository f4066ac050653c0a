"""Finding sequences and numbered frame files in the KITTI folder layouts."""

from __future__ import annotations

import os
from pathlib import Path

from flowcore.errors import DataFormatError, SequenceNotFoundError
from flowcore.kitti._textio import unreadable


def require_root(root: str | Path) -> Path:
    """``root`` as a Path; SequenceNotFoundError when missing or not a folder,
    UnreadableFileError when it cannot be listed."""
    r = Path(root)
    try:
        is_dir = r.is_dir()
        exists = is_dir or r.exists()
    except OSError as exc:  # a parent folder without permission
        raise unreadable(r, exc) from None
    if not exists:
        raise SequenceNotFoundError(f"{r}: KITTI data root does not exist")
    if not is_dir:
        raise SequenceNotFoundError(f"{r}: KITTI data root is a file, expected a folder")
    try:  # a root without read permission would look empty ("not a KITTI root")
        with os.scandir(r):
            pass
    except OSError as exc:
        raise unreadable(r, exc) from None
    return r


def _list(folder: Path) -> list[Path]:
    """The entries of ``folder``; UnreadableFileError when it cannot be listed."""
    try:
        return list(folder.iterdir())
    except OSError as exc:
        raise unreadable(folder, exc) from None


def require_sequence_dir(path: Path, seq: str, *, available: list[str]) -> Path:
    """``path`` when it is a folder, else SequenceNotFoundError listing ``available``."""
    if path.is_dir():
        return path
    raise SequenceNotFoundError(not_found_message(path, seq, available))


def not_found_message(path: Path, seq: str, available: list[str]) -> str:
    listing = ", ".join(sorted(available)) if available else "none"
    return f"{path}: sequence {seq!r} not found (available: {listing})"


def subfolders(folder: Path) -> list[str]:
    if not folder.is_dir():
        return []
    return sorted(p.name for p in _list(folder) if p.is_dir())


def normalise_seq(seq: str | int, *, width: int) -> str:
    """KITTI ids are zero-padded digits: ``9`` and ``"9"`` become ``"09"`` for width 2."""
    s = str(seq)
    return s.zfill(width) if s.isdigit() else s


def read_rgb_image(path: Path):
    """(H, W, 3) uint8 RGB; DataFormatError when OpenCV cannot decode it,
    UnreadableFileError when it cannot be read."""
    import cv2  # imported here: reading labels and poses must not pay for OpenCV
    import numpy as np

    try:
        data = Path(path).read_bytes()
    except OSError as exc:  # cv2.imread would only say "None" for a permission problem
        raise unreadable(path, exc) from None
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if bgr is None:
        raise DataFormatError(path, "is not an image OpenCV can read")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def numbered_files(folder: Path, suffix: str, *, width: int) -> list[Path]:
    """Files ``000000<suffix>``, ``000001<suffix>``, ... in ``folder``, checked gap-free.

    Raises:
        DataFormatError: a file name that is not a frame number, or a missing number (the
            message names the first missing file).
        UnreadableFileError: the folder cannot be listed.
    """
    by_number: dict[int, Path] = {}
    # listed explicitly: Path.glob returns nothing, silently, for a folder it cannot read
    for f in sorted(p for p in _list(folder) if p.name.endswith(suffix)):
        stem = f.name[: -len(suffix)]
        if not stem.isdigit():
            raise DataFormatError(f, f"file name is not a frame number ({width} digits{suffix})")
        if int(stem) in by_number:
            raise DataFormatError(
                f, f"frame {int(stem)} also exists as {by_number[int(stem)].name}"
            )
        by_number[int(stem)] = f
    for expected, got in enumerate(sorted(by_number)):
        if got != expected:
            missing = folder / f"{expected:0{width}d}{suffix}"
            raise DataFormatError(
                missing,
                f"does not exist, but frame {got} does (frames must be numbered 0..N-1 without gaps)",
            )
    return [by_number[i] for i in range(len(by_number))]
