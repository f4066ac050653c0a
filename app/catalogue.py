"""The sequences this server may serve, by id, and their (lazily opened) Sequence objects.

Every sequence id a request names is looked up here before anything else happens, so no
id reaches the file system unchecked. The ids are every sequence the server can open:

- without a KITTI root, the twins ``00`` .. ``21``;
- with one, the sequences found there at start-up (odometry ``sequences/NN``, tracking
  ``training/velodyne/NNNN``, raw ``DATE/DATE_drive_NNNN_sync``; names only, a folder is
  opened when a client first asks for it) and the twins as ``twin-NN``;
- and always the served ``--seq`` (opening it reports what is wrong with it).
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from flowcore.errors import UnreadableFileError
from flowcore.frame import Sequence

SEQ_ID_PATTERN = r"^[A-Za-z0-9_-]{1,32}$"
_SEQ_RE = re.compile(SEQ_ID_PATTERN)

Opener = Callable[[str, Path | None], Sequence]


class UnknownSequence(LookupError):
    pass


TWIN_PREFIX = "twin-"  # the twins' ids beside a KITTI root's


@dataclass(frozen=True)
class CatalogueEntry:
    """``seq`` as requests name it; ``open_id`` as the opener gets it (default ``seq``)."""

    seq: str
    source: str  # "twin" | "kitti"
    open_id: str | None = None


def default_opener(seq: str, data_root: Path | None) -> Sequence:
    from flowcore.sources import open_sequence

    return open_sequence(seq, data_root)


def discover_kitti_ids(root: Path) -> list[str]:
    """Sequence ids of a KITTI odometry (``sequences/NN``), tracking
    (``training/velodyne/NNNN``) or raw (``DATE/DATE_drive_NNNN_sync``) root."""
    from flowcore.kitti.raw import discover_raw_drives

    ids: list[str] = []
    for folder, width in ((root / "sequences", 2), (root / "training" / "velodyne", 4)):
        if folder.is_dir():
            try:
                ids += [
                    p.name
                    for p in folder.iterdir()
                    if p.is_dir() and p.name.isdigit() and len(p.name) == width
                ]
            except OSError as exc:
                raise UnreadableFileError(folder, exc.strerror or type(exc).__name__) from None
    if root.is_dir():
        try:
            ids += discover_raw_drives(root)
        except OSError as exc:
            raise UnreadableFileError(root, exc.strerror or type(exc).__name__) from None
    return sorted(set(ids))


class Catalogue:
    def __init__(
        self,
        entries: list[CatalogueEntry],
        *,
        data_root: Path | None,
        opener: Opener = default_opener,
    ):
        for e in entries:
            if not _SEQ_RE.match(e.seq):
                raise ValueError(f"sequence id {e.seq!r} does not match {SEQ_ID_PATTERN}")
        self._entries = {e.seq: e for e in entries}
        self.data_root = data_root
        self._opener = opener
        self._open: dict[str, Sequence] = {}
        # Opening may take long (a twin is generated on first use); this lock only keeps two
        # requests from opening the same sequence twice and never guards the app's state.
        self._open_lock = threading.Lock()

    @classmethod
    def for_serve(
        cls, seq: str, data_root: Path | None, *, opener: Opener = default_opener
    ) -> Catalogue:
        from flowcore.sources import TWIN_IDS

        seq = normalise_seq_id(seq)
        if data_root is None:
            twins = sorted({*TWIN_IDS, seq})  # an id outside 00-21 fails when opened
            return cls([CatalogueEntry(s, "twin") for s in twins], data_root=None, opener=opener)
        ids = discover_kitti_ids(Path(data_root))
        if seq not in ids:
            ids.append(seq)  # opening it reports what is wrong with the root or the id
        kitti = [CatalogueEntry(s, "kitti") for s in sorted(ids)]
        twins = [CatalogueEntry(f"{TWIN_PREFIX}{t}", "twin", open_id=t) for t in TWIN_IDS]
        return cls(kitti + twins, data_root=Path(data_root), opener=opener)

    def ids(self) -> list[str]:
        return list(self._entries)

    def entry(self, seq: str) -> CatalogueEntry:
        e = self._entries.get(seq) if isinstance(seq, str) else None
        if e is None:
            raise UnknownSequence(
                f"unknown sequence {seq!r}; available: {', '.join(self._entries) or 'none'}"
            )
        return e

    def __contains__(self, seq: object) -> bool:
        return isinstance(seq, str) and seq in self._entries

    def is_open(self, seq: str) -> bool:
        return seq in self._open

    def open(self, seq: str) -> Sequence:
        e = self.entry(seq)
        s = self._open.get(seq)
        if s is not None:
            return s
        with self._open_lock:
            s = self._open.get(seq)
            if s is None:
                root = self.data_root if e.source == "kitti" else None
                s = self._opener(e.open_id or e.seq, root)
                self._open[seq] = s
        return s


def normalise_seq_id(seq: str | int) -> str:
    """KITTI-style ids: ``9`` -> ``"09"``; other ids unchanged (checked against the pattern)."""
    s = str(seq).strip()
    if s.isdigit() and len(s) < 2:
        s = s.zfill(2)
    if not _SEQ_RE.match(s):
        raise ValueError(f"sequence id {s!r} does not match {SEQ_ID_PATTERN}")
    return s
