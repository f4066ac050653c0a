"""Calibration files of KITTI odometry (``calib.txt``) and tracking (``calib/NNNN.txt``);
the raw benchmark's three files are read into a :class:`TrackingCalib` by
:mod:`flowcore.kitti.raw`.

Odometry: ``P0:`` .. ``P3:`` (rectified projections, 3x4) and ``Tr:`` = T_cam0_from_lidar,
camera 0 being rectified already. Tracking: the same P's, ``R_rect`` (3x3 rectifying
rotation of camera 0), ``Tr_velo_cam`` = T_cam0_from_velo (unrectified) and ``Tr_imu_velo``
= T_velo_from_imu; tracking writes the last three keys without a colon.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError
from flowcore.kitti._textio import atomic_write_lines, fmt_row, numbered_lines, parse_floats
from flowcore.kitti.poses import rigidity_problem, se3_from_row

# Spellings of the same key in the tracking, raw and object benchmarks, canonical first.
_ALIASES = {
    "R_rect": ("R_rect", "R0_rect"),
    "Tr_velo_cam": ("Tr_velo_cam", "Tr_velo_to_cam"),
    "Tr_imu_velo": ("Tr_imu_velo", "Tr_imu_to_velo"),
}


def read_calib(path: str | Path, *, text_keys: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read ``KEY: v v ...`` or ``KEY v v ...`` lines into flat float64 arrays by key.

    Lines whose key is in ``text_keys`` (the raw benchmark's ``calib_time: 09-Jan-2012
    13:57:47``) are skipped unread.

    Raises:
        DataFormatError: naming the line, for a non-number, a line without values, or a
            key given twice.
    """
    p = Path(path)
    out: dict[str, np.ndarray] = {}
    for line, tokens in numbered_lines(p):
        head = tokens[0]
        if ":" in head:
            # "P0:" or "P0:7.2e+02" (no space after the colon)
            key, _, rest = head.partition(":")
            values = ([rest] if rest else []) + tokens[1:]
        else:
            key, values = head, tokens[1:]
        if not key:
            raise DataFormatError(p, f"line starts without a key: {tokens[0]!r}", line=line)
        if key in text_keys:
            continue
        if not values:
            raise DataFormatError(p, f"key {key!r} has no values", line=line)
        if key in out:
            raise DataFormatError(p, f"key {key!r} given twice", line=line)
        out[key] = np.asarray(parse_floats(values, p, line, what=key), dtype=np.float64)
    return out


def _get(calib: dict[str, np.ndarray], key: str, n: int, path: Path) -> np.ndarray:
    for name in _ALIASES.get(key, (key,)):
        if name in calib:
            v = calib[name]
            if v.size != n:
                raise DataFormatError(path, f"key {name!r} has {v.size} numbers, expected {n}")
            return v
    raise DataFormatError(path, f"missing key {key!r} (found: {', '.join(calib) or 'none'})")


def _rigid(calib: dict[str, np.ndarray], key: str, path: Path) -> np.ndarray:
    T = se3_from_row(_get(calib, key, 12, path))
    problem = rigidity_problem(T[:3, :3])
    if problem:
        raise DataFormatError(path, f"key {key!r}: {problem}")
    return T


def _rigid_from_r_t(calib: dict[str, np.ndarray], path: Path) -> np.ndarray:
    """(4, 4) from the raw benchmark's ``R`` (9, row-major) and ``T`` (3) keys."""
    T = np.eye(4)
    T[:3, :3] = _get(calib, "R", 9, path).reshape(3, 3)
    T[:3, 3] = _get(calib, "T", 3, path)
    problem = rigidity_problem(T[:3, :3])
    if problem:
        raise DataFormatError(path, f"key 'R': {problem}")
    return T


def _check_shape(owner: str, name: str, value: np.ndarray, shape: tuple[int, ...]) -> None:
    if np.shape(value) != shape:
        raise ValueError(f"{owner}.{name} has shape {np.shape(value)}, expected {shape}")


def nearest_rigid(T: np.ndarray) -> np.ndarray:
    """(4, 4) T with its rotation replaced by the nearest rotation matrix (SVD).

    KITTI's calibration rotations have 7 significant digits, so R^T R - I is ~1e-7; poses
    composed with them should be rigid exactly for ``invert_se3`` to be the inverse.
    """
    T = np.asarray(T, dtype=np.float64)
    _check_shape("nearest_rigid", "T", T, (4, 4))
    U, _, Vt = np.linalg.svd(T[:3, :3])
    out = T.copy()
    out[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    out[3] = (0, 0, 0, 1)
    return out


def T_cam_from_rectcam0(P: np.ndarray) -> np.ndarray:
    """(4, 4) pure translation from rectified camera 0 to the camera of projection P (3, 4).

    KITTI's rectified P_i = K_i [I | t_i], so t_i = K_i^-1 P_i[:, 3]; this is
    ``P[0, 3] / P[0, 0]`` along x when the other entries of the last column are zero, as in
    odometry. Projecting with ``P[:, :3]`` in that frame equals projecting with P in camera 0.
    """
    P = np.asarray(P, dtype=np.float64)
    _check_shape("T_cam_from_rectcam0", "P", P, (3, 4))
    T = np.eye(4)
    T[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])
    return T


@dataclass(frozen=True)
class OdometryCalib:
    """KITTI odometry calibration.

    Attributes:
        P0, P1, P2, P3: (3, 4) rectified projection matrices (image from camera-0 frame).
        T_cam0_from_lidar: (4, 4) calib ``Tr``, lidar into rectified camera 0.
    """

    P0: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    P3: np.ndarray
    T_cam0_from_lidar: np.ndarray

    def __post_init__(self) -> None:
        for name in ("P0", "P1", "P2", "P3"):
            _check_shape("OdometryCalib", name, getattr(self, name), (3, 4))
        _check_shape("OdometryCalib", "T_cam0_from_lidar", self.T_cam0_from_lidar, (4, 4))

    @property
    def T_cam2_from_lidar(self) -> np.ndarray:
        """(4, 4) lidar into the rectified left colour camera (project with ``P2[:, :3]``)."""
        return T_cam_from_rectcam0(self.P2) @ self.T_cam0_from_lidar


def read_odometry_calib(path: str | Path) -> OdometryCalib:
    """Read an odometry ``calib.txt``; DataFormatError naming a missing or malformed key."""
    p = Path(path)
    c = read_calib(p)
    Ps = [_get(c, f"P{i}", 12, p).reshape(3, 4) for i in range(4)]
    return OdometryCalib(*Ps, T_cam0_from_lidar=_rigid(c, "Tr", p))


def write_odometry_calib(path: str | Path, calib: OdometryCalib) -> Path:
    """Write an odometry ``calib.txt`` (``KEY: 12 numbers``, atomically)."""
    lines = [f"P{i}: {fmt_row(getattr(calib, f'P{i}'))}" for i in range(4)]
    lines.append(f"Tr: {fmt_row(calib.T_cam0_from_lidar[:3, :4])}")
    return atomic_write_lines(path, lines)


@dataclass(frozen=True)
class TrackingCalib:
    """KITTI tracking calibration.

    Attributes:
        P0, P1, P2, P3: (3, 4) rectified projection matrices (image from rectified camera 0).
        R_rect: (3, 3) rotation from camera 0 into rectified camera 0.
        T_cam_from_velo: (4, 4) ``Tr_velo_cam``, lidar into (unrectified) camera 0.
        T_velo_from_imu: (4, 4) ``Tr_imu_velo``, GPS/IMU into lidar.
    """

    P0: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    P3: np.ndarray
    R_rect: np.ndarray
    T_cam_from_velo: np.ndarray
    T_velo_from_imu: np.ndarray

    def __post_init__(self) -> None:
        for name in ("P0", "P1", "P2", "P3"):
            _check_shape("TrackingCalib", name, getattr(self, name), (3, 4))
        _check_shape("TrackingCalib", "R_rect", self.R_rect, (3, 3))
        _check_shape("TrackingCalib", "T_cam_from_velo", self.T_cam_from_velo, (4, 4))
        _check_shape("TrackingCalib", "T_velo_from_imu", self.T_velo_from_imu, (4, 4))

    @property
    def T_rectcam_from_velo(self) -> np.ndarray:
        """(4, 4) lidar into rectified camera 0, the frame of the label locations."""
        R = np.eye(4)
        R[:3, :3] = self.R_rect
        return R @ self.T_cam_from_velo

    @property
    def T_cam2_from_lidar(self) -> np.ndarray:
        """(4, 4) lidar into the rectified left colour camera (project with ``P2[:, :3]``)."""
        return T_cam_from_rectcam0(self.P2) @ self.T_rectcam_from_velo


def read_tracking_calib(path: str | Path) -> TrackingCalib:
    """Read a tracking ``calib/NNNN.txt``; DataFormatError naming a missing or malformed key."""
    p = Path(path)
    c = read_calib(p)
    Ps = [_get(c, f"P{i}", 12, p).reshape(3, 4) for i in range(4)]
    R_rect = _get(c, "R_rect", 9, p).reshape(3, 3)
    problem = rigidity_problem(R_rect)
    if problem:
        raise DataFormatError(p, f"key 'R_rect': {problem}")
    return TrackingCalib(
        *Ps,
        R_rect=R_rect,
        T_cam_from_velo=_rigid(c, "Tr_velo_cam", p),
        T_velo_from_imu=_rigid(c, "Tr_imu_velo", p),
    )


def write_tracking_calib(path: str | Path, calib: TrackingCalib) -> Path:
    """Write a tracking calib file as KITTI does (P's with a colon, the rest without)."""
    lines = [f"P{i}: {fmt_row(getattr(calib, f'P{i}'))}" for i in range(4)]
    lines.append(f"R_rect {fmt_row(calib.R_rect)}")
    lines.append(f"Tr_velo_cam {fmt_row(calib.T_cam_from_velo[:3, :4])}")
    lines.append(f"Tr_imu_velo {fmt_row(calib.T_velo_from_imu[:3, :4])}")
    return atomic_write_lines(path, lines)
