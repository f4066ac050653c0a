"""Finding sequences and numbered frame files in the KITTI folder layouts."""

from __future__ import annotations

from pathlib import Path

from flowcore.errors import DataFormatError, SequenceNotFoundError


def require_root(root: str | Path) -> Path:
    """``root`` as a Path; SequenceNotFoundError when missing or not a folder."""
    r = Path(root)
    if not r.exists():
        raise SequenceNotFoundError(f"{r}: KITTI data root does not exist")
    if not r.is_dir():
        raise SequenceNotFoundError(f"{r}: KITTI data root is a file, expected a folder")
    return r


def require_sequence_dir(path: Path, seq: str, *, available: list[str]) -> Path:
    """``path`` when it is a folder, else SequenceNotFoundError listing ``available``."""
    if path.is_dir():
        return path
    raise SequenceNotFoundError(not_found_message(path, seq, available))


def not_found_message(path: Path, seq: str, available: list[str]) -> str:
    listing = ", ".join(sorted(available)) if available else "none"
    return f"{path}: sequence {seq!r} not found (available: {listing})"


def subfolders(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def normalise_seq(seq: str | int, *, width: int) -> str:
    """KITTI ids are zero-padded digits: ``9`` and ``"9"`` become ``"09"`` for width 2."""
    s = str(seq)
    return s.zfill(width) if s.isdigit() else s


def read_rgb_image(path: Path):
    """(H, W, 3) uint8 RGB; DataFormatError when OpenCV cannot decode it."""
    import cv2  # imported here: reading labels and poses must not pay for OpenCV

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataFormatError(path, "is not an image OpenCV can read")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def numbered_files(folder: Path, suffix: str, *, width: int) -> list[Path]:
    """Files ``000000<suffix>``, ``000001<suffix>``, ... in ``folder``, checked gap-free.

    Raises:
        DataFormatError: a file name that is not a frame number, or a missing number (the
            message names the first missing file).
    """
    by_number: dict[int, Path] = {}
    for f in sorted(folder.glob(f"*{suffix}")):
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
