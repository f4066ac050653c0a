"""Atomic file writes: a temp file in the target folder, fsync, then ``os.replace``.

A reader never sees a half-written file, and a process killed mid-write leaves at most a
stray ``*.tmp-*`` file that is ignored.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fileobj)`` on a temp file beside ``path`` and rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            # fsync/write name no file: name the one being written (ENOSPC on a full disk)
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _os_reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def ensure_writable_dir(path: str | Path) -> Path:
    """Create folder ``path`` (and its parents) and prove a file can be made in it.

    Raises FlowvizError ``PATH: cannot write here (REASON)`` for a read-only file
    system, a folder without write permission, or a path under a regular file, before
    any work is done. A full disk shows only when bytes are written: see
    :func:`output_errors`.
    """
    from flowcore.errors import FlowvizError

    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise FlowvizError(f"{path}: exists and is not a folder")
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FlowvizError(
            f"{exc.filename or path}: cannot write here ({_os_reason(exc)})"
        ) from None
    try:
        fd, probe = tempfile.mkstemp(dir=path, prefix=".flowviz-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:  # the folder, not the probe's random name
        raise FlowvizError(f"{path}: cannot write here ({_os_reason(exc)})") from None
    return path


class output_errors:  # noqa: N801 (used as a context manager, like contextlib's)
    """``with output_errors(OUT):`` turns an OSError into FlowvizError
    ``PATH: cannot write the outputs (REASON)``, naming the file the OS names or OUT
    (e.g. ``No space left on device``, ``Read-only file system``)."""

    def __init__(self, out: str | Path):
        self.out = Path(out)

    def __enter__(self) -> output_errors:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is None or not isinstance(exc, OSError):
            return False
        from flowcore.errors import FlowvizError

        where = exc.filename or self.out
        raise FlowvizError(f"{where}: cannot write the outputs ({_os_reason(exc)})") from None


@contextlib.contextmanager
def stdout_to_stderr():
    """Point file descriptor 1 at stderr for the block: C/C++ libraries (KISS-ICP's core)
    print there, and stdout holds a command's one JSON object."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
