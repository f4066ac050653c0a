"""A label-free check of the teacher's ego motion: does the grid pair agree with it?

Lidar odometry fails where the scene is degenerate for it: on a straight road between
long walls, scan-to-map ICP cannot see the motion along the road. Measured on twin 01 and
03 (highway and straight avenue), KISS-ICP's default configuration reports a standstill
(|t| < 0.15 m) on every pair while the car drives 2.2 and 1.4 m per frame; those pairs
were a quarter of the teacher's training labels, all of them full-confidence static
targets that are wrong by 9-15 cells.

The check is independent of the odometry: DIS flow between the two grids' max-height
images, fitted by a robust rigid motion over the tall occupied cells (three iterations of
Cauchy reweighting, scale 1 cell). The teacher's motion passes when its translation is
within ``max_disagreement_m`` of that fit. A pair that fails gets no teacher label at all
(its training windows keep only the paper's objective): neither motion can be trusted.

Measured on twin 00-07 (every 10th pair): the fit is within 0.08 m of the true motion on
every pair, KISS-ICP within 0.05 m except on 01 and 03 (1.4-2.2 m). The fit has a failure
of its own: a scene of posts on a regular lattice, driven at half the lattice period per
frame, aliases DIS (the toy street of the tests at 1.5 m per frame, posts every 3 m, gives
+0.74 m for -1.5 m); there the two disagree and the pair is dropped, which is safe.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from flowcore.grid.spec import GridSpec, flow_cells_to_metres

CHECK_VERSION = 1
HEIGHT_CUT_M = 0.3
CAUCHY_SCALE_CELLS = 1.0
REWEIGHT_ITERS = 3
MIN_CELLS = 50


def flow_motion_2d(
    image_1: np.ndarray, image_2: np.ndarray, spec: GridSpec
) -> tuple[np.ndarray, np.ndarray] | None:
    """(R (2, 2), t (2,) metres) of frame 2 from frame 1 in the lidar x-y plane, robustly
    fitted to DIS flow between two (H, W) uint8 max-height images
    (:func:`flowcore.eval.baselines.layer_image_u8`); None when fewer than ``MIN_CELLS``
    tall occupied cells exist."""
    from flowcore.eval.baselines import MAX_HEIGHT_RANGE_M, dis_u8
    from flowcore.losses.rigid import fit_rigid_2d_numpy

    cut = HEIGHT_CUT_M / MAX_HEIGHT_RANGE_M * 255.0
    rows, cols = np.nonzero(image_1 > cut)
    if len(rows) < MIN_CELLS:
        return None
    flow = dis_u8(image_1, image_2).transpose(2, 0, 1)[:, rows, cols]  # (2, N) cells
    p1 = spec.colrow_to_xy(np.stack([cols, rows], axis=-1).astype(np.float64))
    d = flow_cells_to_metres(flow[:, :, None].astype(np.float64), spec.cell_m)[:, :, 0]
    p2 = p1 + d.T
    w = np.ones(len(p1))
    for _ in range(REWEIGHT_ITERS):
        R, t = fit_rigid_2d_numpy(p1, p2, w)
        r_cells = np.linalg.norm(p1 @ R.T + t - p2, axis=1) / spec.cell_m
        w = 1.0 / (1.0 + np.square(r_cells / CAUCHY_SCALE_CELLS))
    return fit_rigid_2d_numpy(p1, p2, w)


def motion_disagreement_m(
    T_2_from_1: np.ndarray, image_1: np.ndarray, image_2: np.ndarray, spec: GridSpec
) -> float:
    """|t_odometry - t_flow| in metres (x-y) for one pair; inf when the grids give no fit."""
    fit = flow_motion_2d(image_1, image_2, spec)
    if fit is None:
        return float("inf")
    return float(np.linalg.norm(np.asarray(T_2_from_1)[:2, 3] - fit[1]))


def sequence_disagreements_m(
    images: list[np.ndarray], poses: np.ndarray, spec: GridSpec, *, cache: Path | None = None
) -> np.ndarray:
    """(n - 1,) :func:`motion_disagreement_m` of the pairs (i, i + 1) of n frames, given
    their (H, W) uint8 max-height images (a list, or a callable i -> image) and (n, 4, 4)
    odometry poses T_world_from_lidar; read from / written to ``cache`` (.npy) if given."""
    if cache is not None and cache.is_file():
        out = np.load(cache)
        if out.shape == (len(poses) - 1,):
            return out
    get = images if callable(images) else images.__getitem__
    out = np.empty(len(poses) - 1)
    prev = get(0)
    for i in range(len(poses) - 1):
        nxt = get(i + 1)
        T = np.linalg.inv(poses[i + 1]) @ poses[i]
        out[i] = motion_disagreement_m(T, prev, nxt, spec)
        prev = nxt
    if cache is not None:
        from flowcore.fileio import atomic_write_bytes

        buf = io.BytesIO()
        np.save(buf, out)
        cache.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(cache, buf.getvalue())
    return out


def check_cache_name(poses: np.ndarray, spec: GridSpec, grid_key: str) -> str:
    """A file name keyed on the poses, the grid and the check's version."""
    h = hashlib.sha256()
    h.update(f"{CHECK_VERSION}|{spec.extent_m}|{spec.cell_m}|{grid_key}".encode())
    h.update(np.ascontiguousarray(poses).tobytes())
    return f"check_{h.hexdigest()[:16]}.npy"
