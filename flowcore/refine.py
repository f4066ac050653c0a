"""Test-time refinement of the network's flow and ego motion (issue 16, ``docs/model.md``
"Refinement after the rigid fit").

**The ego motion** (:func:`refine_ego`): the network's rigid fit is the start of a direct
registration of the two max-height images on the cells the network calls static and tall
(at least 0.3 m high): Gauss-Newton over (yaw, x, y) on Gaussian-smoothed images, sigma 2,
1 then 0.5 cell, with Huber weights (0.05 m), chosen on twin 08 (``docs/model.md``). On
every 10th pair of twin 08's frames 0-200 it took the yaw's mean error from 0.068 to
0.013 deg and the translation's from 0.050 to 0.014 m (measured with Huber 0.1 m).

**The flow** (:func:`refine_objects`):

The network's flow is good on the static world and blurred on movers (its moving-cell EPE
on twin 08 is 1.5x the teacher's). After the rigid fit, the same rules that make the
teacher's labels (:func:`flowcore.teacher.flow.teacher_flow`, :data:`flowcore.teacher.SEARCH_LABELS`)
are run with the network's flow in the place of DIS:

- occupied cells the ego motion explains take the fitted ego flow exactly;
- the tall cells whose network flow leaves the ego flow by more than 1.5 cells (and that
  the ego motion leaves unexplained) are clustered; each cluster, grown by 3 cells and by
  the small object it lies on, gets the one translation that best explains its heights in
  the other grid (:func:`flowcore.teacher.register.register_cluster`), when that
  translation is clear;
- every other cell (empty, doubted, an unclear cluster) keeps the network's flow.

Nothing here is learned or reads ground truth; the network supplies the candidates and the
ego motion, the registration the movers' translations. Pure numpy, (H, W) grids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from flowcore.grid.spec import GridSpec

# the modes of FlowPipeline.refine: "none"; "objects" (the flow only); "ego_objects" (the
# ego motion first, then the flow on the refined ego motion), what the shipped pipeline runs
REFINE_MODES = ("none", "objects", "ego_objects")
DEFAULT_REFINE = "ego_objects"
# the --refine option of flowviz eval and extract
REFINE_HELP = (
    "after the network's rigid fit: ego_objects (default: the ego motion registered, then "
    "the movers), objects (the movers only) or none (the network's flow and fit as they "
    "are; docs/model.md)"
)
# the cells the ego registration uses: at least this tall (the teacher's height cut) and
# within this many cells of the network's own ego flow
EGO_MIN_HEIGHT_M = 0.3
EGO_STATIC_RESIDUAL_CELLS = 1.5


@dataclass(frozen=True)
class RefinedFlow:
    """flow: (2, H, W) float32 cells (d_col, d_row) at frame-1 cells; moving: (H, W) bool,
    the cells a registered mover holds; n_objects: movers registered."""

    flow: np.ndarray
    moving: np.ndarray
    n_objects: int


def check_refine_mode(mode: str) -> str:
    if mode not in REFINE_MODES:
        raise ValueError(f"refine {mode!r}: choose one of {', '.join(REFINE_MODES)}")
    return mode


def refine_objects(
    image_1_u8: np.ndarray,
    image_2_u8: np.ndarray,
    flow_fw_cells: np.ndarray,
    flow_bw_cells: np.ndarray,
    ego_flow_cells: np.ndarray,
) -> RefinedFlow:
    """The network's forward flow refined (module docstring).

    Args:
        image_1_u8, image_2_u8: (H, W) uint8 max-height images of both grids
            (:func:`flowcore.eval.baselines.layer_image_u8`), 0 = empty.
        flow_fw_cells: (2, H, W) the network's f_{2<-1} at frame-1 cells.
        flow_bw_cells: (2, H, W) its f_{1<-2} at frame-2 cells (read only by the teacher's
            "fb" evidence; the search labels use the warp evidence).
        ego_flow_cells: (2, H, W) the fitted rigid motion's flow at frame-1 cells.
    """
    from flowcore.teacher import SEARCH_LABELS, teacher_flow

    fw = np.asarray(flow_fw_cells, dtype=np.float32)
    lab = teacher_flow(
        image_1_u8, image_2_u8, np.asarray(ego_flow_cells, np.float32), fw,
        np.asarray(flow_bw_cells, np.float32), SEARCH_LABELS,
    )  # fmt: skip
    decided = (lab.confidence > 0) | lab.moving
    flow = np.where(decided[None], lab.flow, fw).astype(np.float32)
    return RefinedFlow(flow, lab.moving, int(lab.n_movers))


def ego_cells(
    max_height_1_m: np.ndarray,
    occupancy_1: np.ndarray,
    flow_fw_cells: np.ndarray,
    ego_flow_cells: np.ndarray,
) -> np.ndarray:
    """(H, W) bool: the cells :func:`refine_ego` registers: occupied, at least
    :data:`EGO_MIN_HEIGHT_M` tall, with a network flow within
    :data:`EGO_STATIC_RESIDUAL_CELLS` of the fitted ego flow."""
    residual = np.linalg.norm(np.asarray(flow_fw_cells) - np.asarray(ego_flow_cells), axis=0)
    return (
        np.asarray(occupancy_1, bool)
        & (np.asarray(max_height_1_m) >= EGO_MIN_HEIGHT_M)
        & (residual < EGO_STATIC_RESIDUAL_CELLS)
    )


def refine_ego(
    max_height_1_m: np.ndarray,
    max_height_2_m: np.ndarray,
    cells: np.ndarray,
    T_2_from_1: np.ndarray,
    spec: GridSpec,
    *,
    sigmas_cells: tuple[float, ...] = (2.0, 1.0, 0.5),
    iterations: int = 8,
    huber_m: float = 0.05,
    min_cells: int = 50,
    max_change_m: float = 0.5,
    max_change_deg: float = 2.0,
) -> np.ndarray:
    """The planar motion T_2_from_1 (4, 4) refined by registering the two (H, W)
    max-height images (metres) on ``cells`` ((H, W) bool, frame-1 cells), starting from
    ``T_2_from_1``: per smoothing level, Gauss-Newton steps minimising the Huber cost of
    h_2(R x + t) - h_1(x) over the cells' centres x (frame-1 lidar x-y, metres).

    Returns the start unchanged where fewer than ``min_cells`` cells are given, where a
    solve is singular or not finite, where the result moves more than ``max_change_m`` or
    ``max_change_deg`` from the start (a registration that ran off: a corridor leaves the
    motion along it unobserved), or where it does not lower the cost on the finest level.
    z, roll and pitch are zero, as in the rigid fit (:func:`flowcore.eval.trajectory.se2_to_se3`).
    """
    from flowcore.eval.trajectory import se2_to_se3

    T0 = np.asarray(T_2_from_1, dtype=np.float64)
    rows, cols = np.nonzero(cells)
    if len(rows) < min_cells:
        return T0
    h1 = np.asarray(max_height_1_m, np.float64)
    h2 = np.asarray(max_height_2_m, np.float64)
    P = spec.colrow_to_xy(np.stack([cols, rows], -1).astype(np.float64))
    yaw0, t0 = float(np.arctan2(T0[1, 0], T0[0, 0])), T0[:2, 3].astype(np.float64).copy()
    yaw, t = yaw0, t0.copy()

    def sample(img, yaw, t):
        c, s = np.cos(yaw), np.sin(yaw)
        cr = spec.xy_to_colrow(P @ np.array([[c, s], [-s, c]]) + t)
        at = np.stack([cr[:, 1], cr[:, 0]])
        return ndimage.map_coordinates(img, at, order=1, mode="constant", cval=0.0), at

    def huber_cost(r):
        a = np.abs(r)
        return float(np.where(a <= huber_m, 0.5 * a * a, huber_m * (a - 0.5 * huber_m)).sum())

    for sigma in sigmas_cells:
        i1, i2 = ndimage.gaussian_filter(h1, sigma), ndimage.gaussian_filter(h2, sigma)
        g_row, g_col = np.gradient(i2)
        v1 = i1[rows, cols]
        for _ in range(iterations):
            c, s = np.cos(yaw), np.sin(yaw)
            v2, at = sample(i2, yaw, t)
            # d col / d y = d row / d x = -1 / cell (flowcore.grid.spec)
            d_x = -ndimage.map_coordinates(g_row, at, order=1) / spec.cell_m
            d_y = -ndimage.map_coordinates(g_col, at, order=1) / spec.cell_m
            dq_dyaw = np.stack([-s * P[:, 0] - c * P[:, 1], c * P[:, 0] - s * P[:, 1]], -1)
            J = np.stack([d_x * dq_dyaw[:, 0] + d_y * dq_dyaw[:, 1], d_x, d_y], -1)
            r = v2 - v1
            w = np.minimum(1.0, huber_m / np.maximum(np.abs(r), 1e-12))
            Jw = J * w[:, None]
            try:
                step = -np.linalg.solve(Jw.T @ J + 1e-9 * np.eye(3), Jw.T @ r)
            except np.linalg.LinAlgError:
                return T0
            if not np.all(np.isfinite(step)):
                return T0
            yaw, t = yaw + float(step[0]), t + step[1:]
            if np.abs(step).max() < 1e-6:
                break
    if (
        np.linalg.norm(t - t0) > max_change_m
        or abs(np.degrees(yaw - yaw0)) > max_change_deg
        or huber_cost(sample(i2, yaw, t)[0] - v1) >= huber_cost(sample(i2, yaw0, t0)[0] - v1)
    ):
        return T0
    c, s = np.cos(yaw), np.sin(yaw)
    return se2_to_se3(np.array([[c, -s], [s, c]]), t)
