"""Shared plumbing of the KITTI text and binary files: strict reading, atomic writing.

Every reader reports problems as :class:`~flowcore.errors.DataFormatError` with the path and
the 1-based line number; every writer goes through a temporary file in the target folder
and ``os.replace`` so that a reader (the app, a concurrent simulator) never sees half a file.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError


def require_file(path: str | Path) -> Path:
    """``path`` as a Path; DataFormatError when it does not exist or is not a regular file."""
    p = Path(path)
    if not p.exists():
        raise DataFormatError(p, "does not exist")
    if not p.is_file():
        raise DataFormatError(p, "is not a regular file")
    return p


def numbered_lines(path: str | Path) -> Iterator[tuple[int, list[str]]]:
    """(1-based line number, whitespace tokens) of every line of a text file.

    Blank lines at the end of the file are dropped (KITTI files often end with one); a blank
    line before the last data line is an error, because line positions carry frame indices.
    """
    p = require_file(path)
    try:
        text = p.read_text(encoding="ascii")
    except UnicodeDecodeError as exc:
        raise DataFormatError(
            p, f"is not an ASCII text file ({exc.reason} at byte {exc.start})"
        ) from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    for i, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens:
            raise DataFormatError(p, "empty line", line=i)
        yield i, tokens


def parse_floats(tokens: Sequence[str], path: Path, line: int, *, what: str) -> list[float]:
    """Tokens as finite floats; DataFormatError naming the offending token otherwise."""
    values = []
    for col, tok in enumerate(tokens, start=1):
        try:
            v = float(tok)
        except ValueError:
            raise DataFormatError(
                path, f"{what}: field {col} is not a number: {tok!r}", line=line
            ) from None
        if not math.isfinite(v):
            raise DataFormatError(path, f"{what}: field {col} is not finite: {tok!r}", line=line)
        values.append(v)
    return values


def parse_int(token: str, path: Path, line: int, *, what: str) -> int:
    """A token as an integer (``"3"`` or an integral float such as ``"3.0"``)."""
    try:
        return int(token)
    except ValueError:
        pass
    try:
        v = float(token)
    except ValueError:
        raise DataFormatError(path, f"{what} is not an integer: {token!r}", line=line) from None
    if not math.isfinite(v) or v != int(v):
        raise DataFormatError(path, f"{what} is not an integer: {token!r}", line=line)
    return int(v)


def fmt(x: float) -> str:
    """Shortest text that reads back as the same float64 (KITTI readers accept any notation)."""
    return repr(float(x))


def fmt_row(values: np.ndarray) -> str:
    return " ".join(fmt(v) for v in np.asarray(values, dtype=np.float64).ravel())


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` atomically (:func:`flowcore.fileio.atomic_write_bytes`)."""
    from flowcore.fileio import atomic_write_bytes as _write

    return _write(path, data)


def atomic_write_lines(path: str | Path, lines: Sequence[str]) -> Path:
    text = "".join(line + "\n" for line in lines)
    return atomic_write_bytes(path, text.encode("ascii"))
