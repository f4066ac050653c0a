"""Open a sequence by id: the synthetic twin when no KITTI root is given, else KITTI.

``--seq 09`` with no ``--data`` anywhere in the CLI means twin 09 (DESIGN.md); with a root,
the layout (odometry ``sequences/``, tracking ``training/``, or a raw drive
``DATE/DATE_drive_NNNN_sync/`` named by ``--seq DATE_drive_NNNN_sync``) decides the reader.
"""

from __future__ import annotations

import re
from pathlib import Path

from flowcore.errors import SequenceNotFoundError
from flowcore.frame import Sequence

DATA_ROOT_HELP = (
    "KITTI root: odometry (sequences/NN/velodyne + calib.txt; poses/NN.txt optional), "
    "tracking (training/velodyne/NNNN + oxts + calib) or raw (DATE/DATE_drive_NNNN_sync/"
    "velodyne_points + oxts, the DATE calib_*.txt files; --seq DATE_drive_NNNN_sync)"
)
_TWIN_ID = re.compile(r"^\d{2}$")
_KITTI_ID = re.compile(r"^\d{2}$|^\d{4}$|^\d{4}_\d{2}_\d{2}_drive_\d{4}_sync$")
TWIN_IDS = tuple(f"{i:02d}" for i in range(22))


def validate_seq_id(seq: str, *, twin: bool) -> str:
    """Return ``seq`` if it is a well-formed id, else raise SequenceNotFoundError.

    Ids never reach the file system unchecked: two digits for the twin (00-21) and KITTI
    odometry, four for KITTI tracking, ``DATE_drive_NNNN_sync`` for a KITTI raw drive.
    """
    if not isinstance(seq, str) or len(seq) > 32:
        raise SequenceNotFoundError(f"invalid sequence id {str(seq)[:16]!r}")
    if twin:
        if not _TWIN_ID.match(seq) or seq not in TWIN_IDS:
            raise SequenceNotFoundError(f"no twin sequence {seq!r}; twin ids are 00-21")
    elif not _KITTI_ID.match(seq):
        raise SequenceNotFoundError(
            f"invalid KITTI sequence id {seq!r}: expected NN (odometry), NNNN (tracking) or "
            "DATE_drive_NNNN_sync (raw)"
        )
    return seq


def open_sequence(seq: str, data_root: str | Path | None = None, *, seed: int = 0) -> Sequence:
    """The twin ``seq`` (``data_root`` None) or the KITTI sequence ``seq`` under ``data_root``."""
    if data_root is None:
        from flowcore.sim.twin import open_twin

        return open_twin(validate_seq_id(seq, twin=True), seed=seed)
    from flowcore.kitti import open_kitti

    return open_kitti(Path(data_root), validate_seq_id(seq, twin=False))
