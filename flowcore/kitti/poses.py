"""Trajectories: KITTI ``poses/NN.txt`` (12 floats a line, row-major 3x4) and TUM output.

KITTI odometry poses are ``T_world_from_cam0``, the world being camera 0 of frame 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError
from flowcore.kitti._textio import (
    atomic_write_lines,
    fmt,
    fmt_row,
    numbered_lines,
    parse_floats,
    parse_int,
)

RIGID_TOL = 1e-3  # KITTI writes poses with 7 significant digits; R^T R - I stays ~1e-6
# A translation this far from the first frame's origin (10,000 km) is not a drive: a value
# like 1e308 is finite when read but overflows to inf in every metric computed from it
# (ATE, RPE, drift), which then reach JSON as Infinity. KITTI's longest drive is 5 km.
MAX_TRANSLATION_M = 1e7


def rigidity_problem(R: np.ndarray, *, tol: float = RIGID_TOL) -> str | None:
    """Why a 3x3 matrix is not a rotation, or None when it is one within ``tol``.

    A rotation has orthonormal columns (max |R^T R - I| <= tol) and det R = 1 (|det R - 1|
    <= tol); det R = -1 is a reflection (a mirrored pose, e.g. a flipped axis).
    """
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > tol:
        return f"rotation is not orthonormal: max |R^T R - I| = {err:.3g} > {tol:g}"
    det = float(np.linalg.det(R))
    if det < 0:
        return f"rotation is a reflection: det R = {det:.6g}"
    if abs(det - 1.0) > tol:
        return f"rotation is not rigid: det R = {det:.6g}, expected 1 within {tol:g}"
    return None


def se3_from_row(values: list[float] | np.ndarray) -> np.ndarray:
    """4x4 transform from 12 row-major numbers of a 3x4 [R | t]."""
    T = np.eye(4)
    T[:3, :4] = np.asarray(values, dtype=np.float64).reshape(3, 4)
    return T


def read_poses_indexed(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a trajectory of 12 floats a line, or 13 with the frame index first.

    Every line must have the same column count. With 12 columns the frame indices are the
    line positions 0..T-1; with 13 they must be non-negative integers, strictly increasing.

    Returns:
        frame_idx: (T,) int64.
        poses: (T, 4, 4) float64, e.g. T_world_from_cam0.

    Raises:
        DataFormatError: naming the line, for a wrong column count, a non-number, a
            non-rigid rotation, or frame indices that are not increasing.
    """
    p = Path(path)
    indices: list[int] = []
    poses: list[np.ndarray] = []
    ncols = None
    for line, tokens in numbered_lines(p):
        if ncols is None:
            if len(tokens) not in (12, 13):
                raise DataFormatError(
                    p,
                    f"expected 12 numbers (or 13 with a frame index), got {len(tokens)}",
                    line=line,
                )
            ncols = len(tokens)
        elif len(tokens) != ncols:
            raise DataFormatError(
                p, f"expected {ncols} numbers like the first line, got {len(tokens)}", line=line
            )
        if ncols == 13:
            idx = parse_int(tokens[0], p, line, what="frame index")
            if idx < 0 or (indices and idx <= indices[-1]):
                prev = indices[-1] if indices else None
                raise DataFormatError(
                    p,
                    f"frame index {idx} must be >= 0 and greater than the previous ({prev})",
                    line=line,
                )
            tokens = tokens[1:]
        else:
            idx = len(indices)
        T = se3_from_row(parse_floats(tokens, p, line, what="pose"))
        problem = rigidity_problem(T[:3, :3])
        if problem:
            raise DataFormatError(p, problem, line=line)
        if np.abs(T[:3, 3]).max() > MAX_TRANSLATION_M:
            raise DataFormatError(
                p,
                f"translation {[float(f'{v:.6g}') for v in T[:3, 3]]} m is beyond "
                f"{MAX_TRANSLATION_M:g} m, not a plausible pose (metrics would overflow)",
                line=line,
            )
        indices.append(idx)
        poses.append(T)
    poses_arr = np.stack(poses) if poses else np.zeros((0, 4, 4))
    return np.asarray(indices, dtype=np.int64), poses_arr


def read_poses(path: str | Path) -> np.ndarray:
    """Read a KITTI poses file (12 floats a line) as (T, 4, 4) float64.

    Raises:
        DataFormatError: naming the line, as :func:`read_poses_indexed`, and for 13 columns.
    """
    p = Path(path)
    for line, tokens in numbered_lines(p):
        if len(tokens) != 12:
            raise DataFormatError(
                p, f"expected 12 numbers (row-major 3x4), got {len(tokens)}", line=line
            )
        break
    return read_poses_indexed(p)[1]


def _check_poses(poses: np.ndarray) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (T, 4, 4), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("poses contain NaN or infinite values")
    if arr.size and np.abs(arr[:, :3, 3]).max() > MAX_TRANSLATION_M:
        raise ValueError(f"poses have a translation beyond {MAX_TRANSLATION_M:g} m")
    for i, T in enumerate(arr):
        if not np.allclose(T[3], (0, 0, 0, 1)):
            raise ValueError(f"pose {i} has bottom row {T[3].tolist()}, expected [0, 0, 0, 1]")
        problem = rigidity_problem(T[:3, :3])
        if problem:
            raise ValueError(f"pose {i}: {problem}")
    return arr


def write_poses(path: str | Path, poses: np.ndarray) -> Path:
    """Write (T, 4, 4) rigid transforms as KITTI lines of 12 floats (atomically).

    Raises:
        ValueError: wrong shape, non-finite values, or a non-rigid pose.
    """
    arr = _check_poses(poses)
    return atomic_write_lines(path, [fmt_row(T[:3, :4]) for T in arr])


def write_poses_tum(path: str | Path, timestamps_s: np.ndarray, poses: np.ndarray) -> Path:
    """Write a TUM trajectory: ``t x y z qx qy qz qw`` a line, quaternion with qw >= 0.

    Args:
        timestamps_s: (T,) seconds.
        poses: (T, 4, 4) rigid transforms.
    """
    arr = _check_poses(poses)
    t = np.asarray(timestamps_s, dtype=np.float64)
    if t.shape != (len(arr),):
        raise ValueError(f"timestamps_s must be ({len(arr)},) to match poses, got {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("timestamps_s contain NaN or infinite values")
    from scipy.spatial.transform import Rotation  # here: reading scans must not pay for scipy

    quats = Rotation.from_matrix(arr[:, :3, :3]).as_quat() if len(arr) else np.zeros((0, 4))
    # q and -q are the same rotation; a fixed sign keeps files comparable line by line
    quats = np.where(quats[:, 3:4] < 0, -quats, quats)
    lines = [
        f"{fmt(ti)} {fmt_row(T[:3, 3])} {fmt_row(q)}"
        for ti, T, q in zip(t, arr, quats, strict=True)
    ]
    return atomic_write_lines(path, lines)
