"""The twin's files in KITTI odometry layout, written so that no reader sees half of one.

``ROOT/sequences/NN/velodyne/NNNNNN.bin``, ``calib.txt``, ``times.txt``, ``label_02.txt``,
``gt/NNNNNN.npz`` (instance_id, velocity_world, points_next_lidar), and ``ROOT/poses/NN.txt``;
with a camera also ``image_2/NNNNNN.png`` and ``gt/camera_NNNNNN.npz`` (:class:`CameraGT`),
vouched for by their own marker ``complete/camera_NNNNNN.json``.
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
from flowcore.frame import CameraGT, FrameGT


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
_CAMERA_GT_KEYS = ("depth", "flow", "visible_next", "moving_mask", "instance_id")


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

    def image_2(self, i: int) -> Path:
        return self.seq_dir / "image_2" / f"{i:06d}.png"

    def camera_gt(self, i: int) -> Path:
        return self.seq_dir / "gt" / f"camera_{i:06d}.npz"

    def camera_marker(self, i: int) -> Path:
        return self.seq_dir / "complete" / f"camera_{i:06d}.json"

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
    for folder, pattern in (
        ("complete", "*.json"),
        ("velodyne", "*.bin"),
        ("gt", "*.npz"),
        ("image_2", "*.png"),
    ):
        for f in (layout.seq_dir / folder).glob(pattern):
            f.unlink()


def clear_camera_frames(layout: TwinLayout) -> None:
    """Remove the images, camera ground truth and camera markers (before images of another
    scale: a folder of mixed sizes is refused by :mod:`flowcore.kitti.images`)."""
    for folder, pattern in (
        ("complete", "camera_*.json"),
        ("gt", "camera_*.npz"),
        ("image_2", "*.png"),
    ):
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


def png_bytes(image: np.ndarray) -> bytes:
    """8-bit RGB PNG of an (H, W, 3) uint8 image (the same pixels give the same bytes)."""
    import cv2

    ok, buf = cv2.imencode(
        ".png", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 3]
    )
    if not ok:
        raise ValueError(f"PNG encoding failed for an image of shape {image.shape}")
    return buf.tobytes()


def write_camera_frame(
    layout: TwinLayout, i: int, image: np.ndarray, gt: CameraGT, camera_key: dict
) -> None:
    """Image, camera ground truth, then the camera marker that vouches for both.

    The marker names the generator version and the camera (``CameraConfig.key()``), so an
    image of another scale or renderer is stale, not served.
    """
    png = png_bytes(image)
    truth = npz_bytes({k: getattr(gt, k) for k in _CAMERA_GT_KEYS})
    atomic_write(layout.image_2(i), png)
    atomic_write(layout.camera_gt(i), truth)
    marker = {
        "version": GENERATOR_VERSION,
        "camera": camera_key,
        "files": {"image_2": _stamp(png), "gt": _stamp(truth)},
    }
    atomic_write(layout.camera_marker(i), json.dumps(marker, sort_keys=True).encode())


def read_camera_frame(
    layout: TwinLayout, i: int, camera_key: dict, size_wh: tuple[int, int]
) -> tuple[np.ndarray, CameraGT] | None:
    """The frame's image and camera ground truth, or None when absent, stale or damaged.

    The image is decoded by :func:`flowcore.kitti.images.read_image`, the reader of real
    KITTI ``image_2`` folders.
    """
    from flowcore.errors import FlowvizError
    from flowcore.kitti.images import read_image

    try:
        marker = json.loads(layout.camera_marker(i).read_bytes())
        if marker.get("version") != GENERATOR_VERSION or marker.get("camera") != camera_key:
            return None
        png = layout.image_2(i).read_bytes()
        truth = layout.camera_gt(i).read_bytes()
        if _stamp(png) != marker["files"]["image_2"] or _stamp(truth) != marker["files"]["gt"]:
            return None
        image = read_image(layout.image_2(i), expect_size_wh=size_wh)
        with np.load(io.BytesIO(truth), allow_pickle=False) as z:
            gt = CameraGT(**{k: z[k] for k in _CAMERA_GT_KEYS})
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, FlowvizError):
        return None
    w, h = size_wh
    if gt.depth.shape != (h, w) or gt.flow.shape != (2, h, w):
        return None
    return image, gt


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
        self._submit(write_frame, self.layout, i, points, gt)

    def write_camera(self, i: int, image: np.ndarray, gt: CameraGT, camera_key: dict) -> None:
        self._submit(write_camera_frame, self.layout, i, image, gt, camera_key)

    def _submit(self, fn, *args) -> None:
        while len(self._pending) >= 2:
            self._pending.pop(0).result()
        self._pending.append(self._pool.submit(fn, *args))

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
    points = read_scan(layout, i)
    gt = None if points is None else read_truth(layout, i, len(points))
    return None if gt is None else (points, gt)


def _marker(layout: TwinLayout, i: int) -> dict | None:
    try:
        marker = json.loads(layout.marker(i).read_bytes())
    except (OSError, ValueError):
        return None
    return (
        marker if isinstance(marker, dict) and marker.get("version") == GENERATOR_VERSION else None
    )


def read_scan(layout: TwinLayout, i: int) -> np.ndarray | None:
    """(N, 4) float32 the frame's scan, or None when it is absent, stale or damaged (its
    ground truth is checked by :func:`read_truth`, when it is read)."""
    marker = _marker(layout, i)
    try:
        scan = layout.velodyne(i).read_bytes()
        if marker is None or _stamp(scan) != marker["files"]["velodyne"]:
            return None
    except (OSError, KeyError, TypeError):
        return None
    return np.frombuffer(scan, dtype="<f4").reshape(-1, 4).astype(np.float32)


def read_truth(layout: TwinLayout, i: int, n_points: int) -> FrameGT | None:
    """The frame's ground truth for its ``n_points`` points, or None when it is absent,
    stale, damaged or not of that scan."""
    marker = _marker(layout, i)
    try:
        truth = layout.gt(i).read_bytes()
        if marker is None or _stamp(truth) != marker["files"]["gt"]:
            return None
        with np.load(io.BytesIO(truth), allow_pickle=False) as z:
            gt = FrameGT(**{k: z[k] for k in _GT_KEYS})
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile):
        return None
    return gt if len(gt.instance_id) == n_points else None


def _stamp(data: bytes) -> dict[str, int]:
    return {"size": len(data), "crc32": zlib.crc32(data)}


def read_manifest(layout: TwinLayout) -> dict | None:
    try:
        return json.loads(layout.manifest.read_bytes())
    except (OSError, ValueError):
        return None


def write_manifest(layout: TwinLayout, manifest: dict) -> None:
    atomic_write(layout.manifest, json.dumps(manifest, sort_keys=True, indent=1).encode())
