"""The teacher's labels for an augmented training window (:class:`flowcore.train.data.PairSource`).

The augmentation turns both scans by ``yaw`` about the sensor and shifts both grids by
``s`` cells; the second scan is turned by ``rel_yaw`` more and its grid shifted by
``rel_s`` more (:mod:`flowcore.train.augment`). A static point p1 of frame 1 is at
``p2 = T p1`` in frame 2 (T = T_2_from_1, the teacher's odometry), so the ego flow of the
augmented pair at the augmented frame-1 cell c is

    c2 = colrow(R(yaw + rel_yaw) T R(-yaw) xy(c - s)) + s + rel_s,     ego(c) = c2 - c

which is exact for the planar part of T. The movers and the confidence come from
:func:`flowcore.teacher.flow.teacher_flow` on the window plus a margin, as the proxy does.
"""

from __future__ import annotations

import numpy as np

from flowcore.grid.spec import GridSpec
from flowcore.teacher.flow import TeacherConfig, TeacherLabels, teacher_flow


def _rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def augmented_ego_flow(
    T_2_from_1: np.ndarray,
    spec: GridSpec,
    *,
    yaw_rad: float,
    shift: tuple[int, int],
    relative_yaw_rad: float,
    relative_shift: tuple[int, int],
    region: tuple[int, int, int, int],
) -> np.ndarray:
    """(2, r1 - r0, c1 - c0) float32 ego flow in cells of the augmented pair on the full
    grid's cells [r0, r1) x [c0, c1) (``region`` = (r0, c0, r1, c1)); ``shift`` and
    ``relative_shift`` are (rows, cols) (module docstring)."""
    r0, c0, r1, c1 = region
    rows, cols = np.mgrid[r0:r1, c0:c1].astype(np.float64)
    c = np.stack([cols, rows], axis=-1)  # (h, w, 2) col, row
    s1 = np.array([shift[1], shift[0]], dtype=np.float64)
    s2 = s1 + np.array([relative_shift[1], relative_shift[0]], dtype=np.float64)
    T = np.asarray(T_2_from_1, dtype=np.float64)
    yaw_T = np.arctan2(T[1, 0], T[0, 0])
    xy1 = spec.colrow_to_xy(c - s1) @ _rot(-yaw_rad).T
    xy2 = xy1 @ _rot(yaw_T).T + T[:2, 3]
    c2 = spec.xy_to_colrow(xy2 @ _rot(yaw_rad + relative_yaw_rad).T) + s2
    return (c2 - c).transpose(2, 0, 1).astype(np.float32)


def window_teacher(
    image_1: np.ndarray,
    image_2: np.ndarray,
    ego_region: np.ndarray,
    region: tuple[int, int, int, int],
    window: tuple[int, int, int, int],
    config: TeacherConfig,
) -> TeacherLabels:
    """The forward teacher labels on ``window`` (r0, c0, r1, c1) of the full grid, computed
    on ``region`` (the window plus a margin, clamped), whose ego flow is ``ego_region``
    (2, h, w). ``image_1``, ``image_2``: the augmented full grids' (H, W) uint8 max-height
    images."""
    from flowcore.eval.baselines import dis_u8

    R0, C0, R1, C1 = region
    a = np.ascontiguousarray(image_1[R0:R1, C0:C1])
    b = np.ascontiguousarray(image_2[R0:R1, C0:C1])
    dis_fw = dis_u8(a, b).transpose(2, 0, 1)
    dis_bw = dis_u8(b, a).transpose(2, 0, 1)
    lab = teacher_flow(a, b, ego_region, dis_fw, dis_bw, config)
    r0, c0, r1, c1 = window
    sl = (slice(r0 - R0, r1 - R0), slice(c0 - C0, c1 - C0))
    return TeacherLabels(
        np.ascontiguousarray(lab.flow[:, sl[0], sl[1]]),
        np.ascontiguousarray(lab.confidence[sl]),
        np.ascontiguousarray(lab.moving[sl]),
        lab.n_movers,
    )
