"""Exceptions raised on bad input, each naming the file, the line and the problem."""

from __future__ import annotations

from pathlib import Path


class FlowvizError(Exception):
    """Base class of every error flowcore raises on purpose."""


class DataFormatError(FlowvizError, ValueError):
    """A data file is malformed.

    The message reads ``PATH:LINE: problem`` (``PATH: problem`` when no line applies), so
    that the CLI can print it as the one-line message the command contract asks for.
    """

    def __init__(self, path: str | Path, problem: str, *, line: int | None = None):
        self.path = Path(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}:{line}" if line is not None else f"{self.path}"
        super().__init__(f"{where}: {problem}")


class UnreadableFileError(DataFormatError):
    """A file or folder that exists but cannot be read (permissions, an I/O error).

    The message reads ``PATH: cannot be read (REASON)``, e.g. ``(Permission denied)``.
    """

    def __init__(self, path: str | Path, reason: str):
        self.reason = reason
        super().__init__(path, f"cannot be read ({reason})")


class SequenceNotFoundError(FlowvizError, LookupError):
    """A sequence id or a data root that does not exist."""


class DegenerateInputError(FlowvizError, ValueError):
    """Input on which an algorithm has no defined answer (e.g. a rigid fit with no weight)."""
