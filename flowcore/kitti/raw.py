"""KITTI raw drives, the layout pykitti's ``raw`` loader reads:

``ROOT/DATE/DATE_drive_NNNN_sync/velodyne_points/data/NNNNNNNNNN.bin`` (scans),
``.../oxts/data/NNNNNNNNNN.txt`` (one GPS/IMU line of 30 values a frame),
``.../velodyne_points/timestamps.txt`` and ``.../image_02/data/NNNNNNNNNN.png`` (optional),
and, once per DATE, ``ROOT/DATE/calib_velo_to_cam.txt`` (``R``, ``T``: T_cam0_from_velo,
unrectified), ``calib_imu_to_velo.txt`` (``R``, ``T``: T_velo_from_imu) and
``calib_cam_to_cam.txt`` (``R_rect_00``, ``P_rect_00`` .. ``P_rect_03``). Each file starts
with a ``calib_time:`` line of text, which is skipped.

The three files are read into a :class:`~flowcore.kitti.calib.TrackingCalib`, so that a
raw drive is calibrated exactly as a tracking sequence, and poses come from oxts as for
tracking: ``T_world_from_lidar = T_world_from_imu @ inv(T_velo_from_imu)``, re-expressed so
that the lidar of frame 0 is the world origin. A raw drive has no boxes (its tracklet XML
is not read). The sequence id is the drive folder's name, ``DATE_drive_NNNN_sync``.
"""

from __future__ import annotations

import datetime as dt
import re
from pathlib import Path

import numpy as np

from flowcore.conventions import FRAME_DT_S, invert_se3
from flowcore.errors import DataFormatError, SequenceNotFoundError
from flowcore.frame import Frame, Sequence
from flowcore.kitti._layout import numbered_files, read_rgb_image, require_root
from flowcore.kitti._textio import (
    atomic_write_lines,
    fmt_row,
    numbered_lines,
    os_errors_as_data_errors,
)
from flowcore.kitti.calib import (
    TrackingCalib,
    _get,
    _rigid_from_r_t,
    nearest_rigid,
    read_calib,
)
from flowcore.kitti.oxts import OXTS_FIELDS, oxts_to_poses, poses_to_oxts, read_oxts
from flowcore.kitti.poses import rigidity_problem
from flowcore.kitti.velodyne import read_velodyne_bin, write_velodyne_bin

RAW_DRIVE_PATTERN = r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$"
_RAW_DRIVE = re.compile(RAW_DRIVE_PATTERN)
_DATE = re.compile(r"^\d{4}_\d{2}_\d{2}$")
RAW_WIDTH = 10  # raw file names: 0000000000.bin
CALIB_FILES = ("calib_velo_to_cam.txt", "calib_imu_to_velo.txt", "calib_cam_to_cam.txt")


def is_raw_drive_id(seq: object) -> bool:
    """True for ``DATE_drive_NNNN_sync`` (e.g. ``2011_09_26_drive_0001_sync``)."""
    return isinstance(seq, str) and _RAW_DRIVE.match(seq) is not None


def raw_drive_dir(root: Path, drive: str) -> Path:
    """``root/DATE/drive``, or ``root/drive`` when ``root`` is the DATE folder itself."""
    date = drive[:10]
    if root.name == date and (root / drive).is_dir():
        return root / drive
    return root / date / drive


def discover_raw_drives(root: Path) -> list[str]:
    """The raw drives under ``root`` (``DATE/DATE_drive_NNNN_sync/velodyne_points``), or
    under the DATE folder ``root`` itself; names only, nothing is read."""
    dates = (
        [root]
        if _DATE.match(root.name)
        else sorted(p for p in root.iterdir() if p.is_dir() and _DATE.match(p.name))
    )
    out = []
    for d in dates:
        out += [
            p.name
            for p in d.iterdir()
            if is_raw_drive_id(p.name)
            and p.name.startswith(d.name)
            and (p / "velodyne_points").is_dir()
        ]
    return sorted(out)


def read_raw_calib(date_dir: str | Path) -> TrackingCalib:
    """The three calibration files of a raw DATE folder as a TrackingCalib.

    Raises:
        DataFormatError: a missing file, key or malformed value, naming the file.
    """
    d = Path(date_dir)
    velo_path, imu_path, cam_path = (d / name for name in CALIB_FILES)
    velo = read_calib(velo_path, text_keys=("calib_time",))
    imu = read_calib(imu_path, text_keys=("calib_time",))
    cam = read_calib(cam_path, text_keys=("calib_time",))
    Ps = [_get(cam, f"P_rect_0{i}", 12, cam_path).reshape(3, 4) for i in range(4)]
    R_rect = _get(cam, "R_rect_00", 9, cam_path).reshape(3, 3)
    problem = rigidity_problem(R_rect)
    if problem:
        raise DataFormatError(cam_path, f"key 'R_rect_00': {problem}")
    return TrackingCalib(
        *Ps,
        R_rect=R_rect,
        T_cam_from_velo=_rigid_from_r_t(velo, velo_path),
        T_velo_from_imu=_rigid_from_r_t(imu, imu_path),
    )


def write_raw_calib(date_dir: str | Path, calib: TrackingCalib) -> Path:
    """Write the three calibration files of a raw DATE folder as KITTI does (a
    ``calib_time:`` text line first); returns the folder."""
    d = Path(date_dir)
    stamp = "calib_time: 09-Jan-2012 13:57:47"

    def r_t(T: np.ndarray) -> list[str]:
        return [stamp, f"R: {fmt_row(T[:3, :3])}", f"T: {fmt_row(T[:3, 3])}"]

    atomic_write_lines(d / CALIB_FILES[0], r_t(calib.T_cam_from_velo))
    atomic_write_lines(d / CALIB_FILES[1], r_t(calib.T_velo_from_imu))
    cam = [stamp, "corner_dist: 9.950000e-02"]
    for i in range(4):  # one rectifying rotation for all four cameras (ours reads camera 0's)
        cam += [f"R_rect_0{i}: {fmt_row(calib.R_rect)}"]
        cam += [f"P_rect_0{i}: {fmt_row(getattr(calib, f'P{i}'))}"]
    atomic_write_lines(d / CALIB_FILES[2], cam)
    return d


def read_raw_timestamps(path: str | Path) -> np.ndarray:
    """(T,) seconds since the first line of ``2011-09-26 13:02:25.964389445`` lines.

    Raises:
        DataFormatError: naming the line, for a malformed or decreasing time.
    """
    p = Path(path)
    out: list[float] = []
    day0 = None
    for line, tokens in numbered_lines(p):
        try:
            if len(tokens) != 2:
                raise ValueError
            day = dt.date.fromisoformat(tokens[0])
            h, m, s = tokens[1].split(":")
            secs = int(h) * 3600 + int(m) * 60 + float(s)
        except ValueError:
            raise DataFormatError(
                p, f"expected 'YYYY-MM-DD HH:MM:SS.fraction', got {' '.join(tokens)!r}", line=line
            ) from None
        day0 = day if day0 is None else day0
        t = (day - day0).days * 86400.0 + secs
        if out and t < out[-1]:
            raise DataFormatError(p, "time is before the previous line's", line=line)
        out.append(t)
    t = np.asarray(out, dtype=np.float64)
    return t - t[0] if len(t) else t


def _timestamp_line(t: float) -> str:
    base = dt.datetime(2011, 9, 26, 13, 2, 25) + dt.timedelta(seconds=float(t))
    return base.strftime("%Y-%m-%d %H:%M:%S.%f") + "000"


def write_raw_drive(
    root: str | Path,
    drive: str,
    scans: list[np.ndarray],
    oxts: np.ndarray,
    calib: TrackingCalib,
    *,
    times_s: np.ndarray | None = None,
) -> Path:
    """Write a raw drive ``root/DATE/drive``: scans, one oxts file a frame, the DATE's
    calibration (:func:`write_raw_calib`) and the scans' and oxts' timestamps (``times_s``
    seconds from the first frame, default 0.1 s apart), as pykitti's raw loader reads them.

    Returns:
        The drive folder.

    Raises:
        ValueError: a drive id that is not ``DATE_drive_NNNN_sync``, or oxts rows that do
            not match the scans.
    """
    if not is_raw_drive_id(drive):
        raise ValueError(f"drive {drive!r} does not match {RAW_DRIVE_PATTERN}")
    ox = np.asarray(oxts, dtype=np.float64)
    if ox.shape != (len(scans), OXTS_FIELDS):
        raise ValueError(f"oxts must be ({len(scans)}, {OXTS_FIELDS}), got {ox.shape}")
    date_dir = Path(root) / drive[:10]
    d = date_dir / drive
    for i, pts in enumerate(scans):
        write_velodyne_bin(d / "velodyne_points" / "data" / f"{i:0{RAW_WIDTH}d}.bin", pts)
        atomic_write_lines(d / "oxts" / "data" / f"{i:0{RAW_WIDTH}d}.txt", [fmt_row(ox[i])])
    t = np.arange(len(scans)) * FRAME_DT_S if times_s is None else np.asarray(times_s, float)
    if t.shape != (len(scans),):
        raise ValueError(f"times_s must be ({len(scans)},), got {t.shape}")
    lines = [_timestamp_line(v) for v in t]
    for sensor in ("velodyne_points", "oxts"):
        atomic_write_lines(d / sensor / "timestamps.txt", lines)
    write_raw_calib(date_dir, calib)
    return d


# KITTI raw 2011_09_26's calib_imu_to_velo.txt (R rounded to the identity): the IMU sits
# 0.81 m behind, 0.32 m left of and 0.80 m below the Velodyne
T_VELO_FROM_IMU_2011_09_26 = np.array(
    [[1.0, 0, 0, -0.8086759], [0, 1.0, 0, 0.3195559], [0, 0, 1.0, -0.7997231], [0, 0, 0, 1]]
)


def tracking_calib_of(sequence: Sequence) -> TrackingCalib:
    """A raw calibration of a sequence: its own TrackingCalib, or an odometry calibration
    (camera 0 rectified already, so ``R_rect`` = I) with 2011_09_26's IMU-to-Velodyne."""
    calib = getattr(sequence, "calib", None)
    if isinstance(calib, TrackingCalib):
        return calib
    if calib is None or not hasattr(calib, "T_cam0_from_lidar"):
        raise ValueError(f"sequence {sequence.name!r} has no KITTI calibration to write")
    return TrackingCalib(
        calib.P0,
        calib.P1,
        calib.P2,
        calib.P3,
        R_rect=np.eye(3),
        T_cam_from_velo=calib.T_cam0_from_lidar,
        T_velo_from_imu=T_VELO_FROM_IMU_2011_09_26,
    )


def write_raw_drive_of(
    sequence: Sequence, root: str | Path, drive: str, frames: range | None = None
) -> Path:
    """Write ``frames`` (default: all) of a sequence with poses (the twin, a KITTI
    sequence) as the raw drive ``root/DATE/drive``: its scans, oxts that give back its
    poses (:func:`~flowcore.kitti.oxts.poses_to_oxts`), its calibration
    (:func:`tracking_calib_of`) and timestamps. Returns the drive folder."""
    frames = range(len(sequence)) if frames is None else frames
    calib = tracking_calib_of(sequence)
    fs = [sequence.frame(i) for i in frames]
    if any(f.T_world_from_lidar is None for f in fs):
        raise ValueError(f"sequence {sequence.name!r} has no poses to turn into oxts")
    T_world_from_imu = np.stack([f.T_world_from_lidar for f in fs]) @ nearest_rigid(
        calib.T_velo_from_imu
    )
    return write_raw_drive(
        root,
        drive,
        [f.points_lidar for f in fs],
        poses_to_oxts(T_world_from_imu),
        calib,
        times_s=np.array([f.timestamp_s for f in fs]) - fs[0].timestamp_s,
    )


class KittiRawSequence(Sequence):
    """Frames of the KITTI raw drive ``drive`` (``DATE_drive_NNNN_sync``) under ``root``.

    Scans, oxts and the three calibration files are required (poses come from oxts);
    ``velodyne_points/timestamps.txt`` is optional (frames are then 0.1 s apart), and so
    are images (``image_02/data``).

    Raises:
        SequenceNotFoundError: ``root`` is missing, the id is not a raw drive id, or the
            drive folder does not exist (the message lists the drives there are).
        DataFormatError: a missing or malformed file, scans and oxts of different counts.
    """

    def __init__(self, root: str | Path, drive: str):
        self.root = require_root(root)
        if not is_raw_drive_id(drive):
            raise SequenceNotFoundError(
                f"{drive!r} is not a KITTI raw drive id (expected DATE_drive_NNNN_sync, e.g. "
                "2011_09_26_drive_0001_sync)"
            )
        self.name = drive
        self.drive_dir = raw_drive_dir(self.root, drive)
        if not self.drive_dir.is_dir():
            available = ", ".join(discover_raw_drives(self.root)) or "none"
            raise SequenceNotFoundError(
                f"{self.drive_dir}: raw drive {drive!r} not found (available: {available})"
            )
        with os_errors_as_data_errors(self.drive_dir):
            self._open()

    def _open(self) -> None:
        d = self.drive_dir
        scan_dir = d / "velodyne_points" / "data"
        if not scan_dir.is_dir():
            raise DataFormatError(scan_dir, "does not exist (KITTI raw scans go there)")
        self.scan_paths = numbered_files(scan_dir, ".bin", width=RAW_WIDTH)
        if not self.scan_paths:
            raise DataFormatError(scan_dir, "holds no .bin scans")
        n = len(self.scan_paths)
        oxts_dir = d / "oxts" / "data"
        if not oxts_dir.is_dir():
            raise DataFormatError(
                oxts_dir, "does not exist (the drive's GPS/IMU, one file a frame)"
            )
        oxts_paths = numbered_files(oxts_dir, ".txt", width=RAW_WIDTH)
        if len(oxts_paths) != n:
            raise DataFormatError(
                oxts_dir, f"has {len(oxts_paths)} files for {n} scans in {scan_dir}"
            )
        rows = []
        for p in oxts_paths:
            ox = read_oxts(p)
            if len(ox) != 1:
                raise DataFormatError(p, f"has {len(ox)} lines, expected 1")
            rows.append(ox[0])
        self.oxts = np.stack(rows)
        self.calib = read_raw_calib(d.parent)
        T_world_from_lidar = oxts_to_poses(self.oxts) @ invert_se3(
            nearest_rigid(self.calib.T_velo_from_imu)
        )
        self._T_world_from_lidar = invert_se3(T_world_from_lidar[0]) @ T_world_from_lidar
        times_path = d / "velodyne_points" / "timestamps.txt"
        if times_path.exists():
            self.times_s = read_raw_timestamps(times_path)
            if len(self.times_s) != n:
                raise DataFormatError(times_path, f"has {len(self.times_s)} lines for {n} scans")
        else:
            self.times_s = np.arange(n) * FRAME_DT_S
        self.image_dir = d / "image_02" / "data"

    def __len__(self) -> int:
        return len(self.scan_paths)

    def poses(self) -> np.ndarray:
        """(T, 4, 4) T_world_from_lidar, world = lidar of frame 0."""
        return self._T_world_from_lidar.copy()

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        image_path = self.image_dir / f"{i:0{RAW_WIDTH}d}.png"
        with os_errors_as_data_errors(image_path):
            has_image = image_path.is_file()
        return Frame(
            index=i,
            points_lidar=read_velodyne_bin(self.scan_paths[i]),
            T_world_from_lidar=self._T_world_from_lidar[i].copy(),
            timestamp_s=float(self.times_s[i]),
            image=read_rgb_image(image_path) if has_image else None,
            P2=self.calib.P2.copy() if has_image else None,
            T_cam2_from_lidar=self.calib.T_cam2_from_lidar if has_image else None,
        )


__all__ = [
    "RAW_DRIVE_PATTERN",
    "KittiRawSequence",
    "discover_raw_drives",
    "is_raw_drive_id",
    "read_raw_calib",
    "read_raw_timestamps",
    "tracking_calib_of",
    "write_raw_calib",
    "write_raw_drive",
    "write_raw_drive_of",
]
