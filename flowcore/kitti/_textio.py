"""Shared plumbing of the KITTI text and binary files: strict reading, atomic writing.

Every reader reports problems as :class:`~flowcore.errors.DataFormatError` with the path and
the 1-based line number; every writer goes through a temporary file in the target folder
and ``os.replace`` so that a reader (the app, a concurrent simulator) never sees half a file.
"""

from __future__ import annotations

import math
import stat
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError, UnreadableFileError


def unreadable(path: str | Path, exc: OSError) -> UnreadableFileError:
    """The error for an OSError met while reading ``path`` (the path the OS names wins)."""
    where = exc.filename if exc.filename is not None else path
    return UnreadableFileError(where, exc.strerror or type(exc).__name__)


@contextmanager
def os_errors_as_data_errors(path: str | Path) -> Iterator[None]:
    """Turn an OSError raised inside (a folder that cannot be listed, a file that cannot be
    opened, ``Path.is_dir`` on a path below a folder without permission) into
    :class:`UnreadableFileError` naming the path, so that it reaches the CLI and the app
    as a one-line message instead of a traceback."""
    try:
        yield
    except OSError as exc:
        raise unreadable(path, exc) from None


def require_file(path: str | Path) -> Path:
    """``path`` as a Path; DataFormatError when it does not exist, is not a regular file
    (a folder, a FIFO or a device, which could block a reader), or cannot be examined."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        raise DataFormatError(p, "does not exist") from None
    except OSError as exc:
        raise unreadable(p, exc) from None
    if stat.S_ISDIR(mode):
        raise DataFormatError(p, "is not a regular file (it is a folder)")
    if not stat.S_ISREG(mode):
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
    except OSError as exc:  # permissions, an I/O error
        raise unreadable(p, exc) from None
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
