"""The twin's files in KITTI odometry layout, written so that no reader sees half of one.

``ROOT/sequences/NN/velodyne/NNNNNN.bin``, ``calib.txt``, ``times.txt``, ``label_02.txt``,
``gt/NNNNNN.npz`` (instance_id, velocity_world, points_next_lidar), and ``ROOT/poses/NN.txt``.
Every file goes through a temporary file and a rename. A frame counts as present only when
its marker ``sequences/NN/complete/NNNNNN.json`` exists, parses, names this generator
version and matches both files' sizes and CRC-32s; the marker is written last, so a
process killed while writing a frame leaves a frame that is detected and regenerated,
never served. The sequence manifest ``sequences/NN/twin.json`` does the same for the
whole-sequence files.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from pathlib import Path

import numpy as np

from flowcore.fileio import atomic_write_bytes
from flowcore.frame import FrameGT


def _source_hash() -> str:
    """Hash of the twin's own source: a cache written by other code is stale, not served."""
    import hashlib

    h = hashlib.sha1()
    for f in sorted(Path(__file__).parent.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


GENERATOR_VERSION = f"twin-1+{_source_hash()}"
_GT_KEYS = ("instance_id", "velocity_world", "points_next_lidar")


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` atomically (:func:`flowcore.fileio.atomic_write_bytes`)."""
    atomic_write_bytes(path, data)


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An ``.npz`` with fixed zip timestamps, so equal arrays give equal bytes (np.savez stamps the clock)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for key, arr in arrays.items():
            npy = io.BytesIO()
            np.lib.format.write_array(npy, np.ascontiguousarray(arr), allow_pickle=False)
            zf.writestr(
                zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0)), npy.getvalue()
            )
    return buf.getvalue()


class TwinLayout:
    """Paths of one sequence ``seq`` under ``root``."""

    def __init__(self, root: Path, seq: str):
        self.root, self.seq = Path(root), seq
        self.seq_dir = self.root / "sequences" / seq

    def velodyne(self, i: int) -> Path:
        return self.seq_dir / "velodyne" / f"{i:06d}.bin"

    def gt(self, i: int) -> Path:
        return self.seq_dir / "gt" / f"{i:06d}.npz"

    def marker(self, i: int) -> Path:
        return self.seq_dir / "complete" / f"{i:06d}.json"

    @property
    def poses(self) -> Path:
        return self.root / "poses" / f"{self.seq}.txt"

    @property
    def calib(self) -> Path:
        return self.seq_dir / "calib.txt"

    @property
    def times(self) -> Path:
        return self.seq_dir / "times.txt"

    @property
    def labels(self) -> Path:
        return self.seq_dir / "label_02.txt"

    @property
    def manifest(self) -> Path:
        return self.seq_dir / "twin.json"


def clear_frames(layout: TwinLayout) -> None:
    """Remove the scans, ground truth and markers of the layout's sequence (before a rewrite:
    left-over frames past the new end would make the scans outnumber the poses)."""
    for folder, pattern in (("complete", "*.json"), ("velodyne", "*.bin"), ("gt", "*.npz")):
        for f in (layout.seq_dir / folder).glob(pattern):
            f.unlink()


def write_frame(layout: TwinLayout, i: int, points: np.ndarray, gt: FrameGT) -> None:
    """Scan, ground truth, then the marker that vouches for both."""
    scan = np.ascontiguousarray(points, dtype="<f4").tobytes()
    truth = npz_bytes({k: getattr(gt, k) for k in _GT_KEYS})
    atomic_write(layout.velodyne(i), scan)
    atomic_write(layout.gt(i), truth)
    marker = {
        "version": GENERATOR_VERSION,
        "files": {"velodyne": _stamp(scan), "gt": _stamp(truth)},
    }
    atomic_write(layout.marker(i), json.dumps(marker, sort_keys=True).encode())


class FrameWriter:
    """Writes frames on a background thread while the caller renders the next one.

    File writing and CRC-32 release the GIL, so on two cores the write of frame i overlaps
    the rendering of frame i + 1. At most two frames wait; leaving the ``with`` block waits
    for all and re-raises the first error.
    """

    def __init__(self, layout: TwinLayout):
        from concurrent.futures import ThreadPoolExecutor

        self.layout = layout
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="twin-writer")
        self._pending: list = []

    def write(self, i: int, points: np.ndarray, gt: FrameGT) -> None:
        while len(self._pending) >= 2:
            self._pending.pop(0).result()
        self._pending.append(self._pool.submit(write_frame, self.layout, i, points, gt))

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(self, *exc) -> None:
        try:
            for f in self._pending:
                f.result()
        finally:
            self._pool.shutdown(wait=True)


def read_frame(layout: TwinLayout, i: int) -> tuple[np.ndarray, FrameGT] | None:
    """The frame's scan and ground truth, or None when they are absent, stale or damaged."""
    try:
        marker = json.loads(layout.marker(i).read_bytes())
        if marker.get("version") != GENERATOR_VERSION:
            return None
        scan = layout.velodyne(i).read_bytes()
        truth = layout.gt(i).read_bytes()
        if _stamp(scan) != marker["files"]["velodyne"] or _stamp(truth) != marker["files"]["gt"]:
            return None
        with np.load(io.BytesIO(truth), allow_pickle=False) as z:
            gt = FrameGT(**{k: z[k] for k in _GT_KEYS})
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile):
        return None
    points = np.frombuffer(scan, dtype="<f4").reshape(-1, 4).astype(np.float32)
    if len(points) != len(gt.instance_id):
        return None
    return points, gt


def _stamp(data: bytes) -> dict[str, int]:
    return {"size": len(data), "crc32": zlib.crc32(data)}


def read_manifest(layout: TwinLayout) -> dict | None:
    try:
        return json.loads(layout.manifest.read_bytes())
    except (OSError, ValueError):
        return None


def write_manifest(layout: TwinLayout, manifest: dict) -> None:
    atomic_write(layout.manifest, json.dumps(manifest, sort_keys=True, indent=1).encode())
