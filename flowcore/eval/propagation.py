"""Box propagation by flow and the tracking IoU (paper, Section V-B and Table I).

The paper moves "the first frame's labelled boxes by the mean flow of each object's cells"
and intersects them with the second frame's boxes. Choices made here (docs/metrics.md):

- an object's cells are the cells whose centres lie inside its footprint (edges included)
  that hold the object in frame 1: occupied (``occupancy_1 > 0``, e.g. the reflection
  count) and, where the max-height layer is given, at least :data:`OBJECT_MIN_HEIGHT_M`
  above the ground. The ground returns inside a footprint are not the object's cells:
  counting them moved boxes by a mix of the object's and the road's flow, and scored the
  twin's ground-truth flow 87.9 % on twin 09's frames 0-300 where the object's cells
  alone score 96.6 % (docs/metrics.md). A box with no such cell falls back to its occupied
  cells, then to every cell of its footprint; a box with no cell at all (outside the
  grid) is not moved;
- translation only, as the paper words it: the yaw is kept unless ``yaw_delta_rad`` is given
  (pass the fitted ego rotation to turn boxes with the sensor frame); z is kept (top view);
- baselines are the same call with other flows: :func:`zero_flow_cells` (boxes not moved)
  and :func:`ego_motion_flow_cells` (every cell moved by the ego motion only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.eval.box_iou import bev_iou, box_corners_bev
from flowcore.frame import Boxes
from flowcore.grid.spec import GridSpec, flow_cells_to_metres

# an object's cells reach at least this high above the ground (the teacher's height cut)
OBJECT_MIN_HEIGHT_M = 0.3


def box_footprint_cells(
    centre_xy: np.ndarray, length_m: float, width_m: float, yaw_rad: float, spec: GridSpec
) -> tuple[np.ndarray, np.ndarray]:
    """(row (N,), col (N,)) int64 of the cells whose centres lie inside one box footprint."""
    corners = box_corners_bev(np.reshape(centre_xy, (1, 2)), length_m, width_m, yaw_rad)[0]
    cr = spec.xy_to_colrow(corners)
    lo = np.clip(np.floor(cr.min(axis=0)).astype(np.int64), 0, spec.size)
    hi = np.clip(np.ceil(cr.max(axis=0)).astype(np.int64) + 1, 0, spec.size)
    cols, rows = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]), indexing="xy")
    xy = spec.colrow_to_xy(np.stack([cols.ravel(), rows.ravel()], axis=-1).astype(np.float64))
    d = xy - np.reshape(centre_xy, (1, 2))
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    along, across = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    eps = 1e-9  # centres exactly on an edge count as inside, whatever the rounding
    inside = (np.abs(along) <= 0.5 * length_m + eps) & (np.abs(across) <= 0.5 * width_m + eps)
    return rows.ravel()[inside], cols.ravel()[inside]


@dataclass(frozen=True)
class BoxFlow:
    """Per-box mean flow. mean_m: (K, 2) dx, dy metres; n_cells: (K,) cells averaged;
    from_occupied: (K,) bool, False where the footprint fallback (or no cell) was used;
    from_object: (K,) bool, True where the object's tall cells were averaged."""

    mean_m: np.ndarray
    n_cells: np.ndarray
    from_occupied: np.ndarray
    from_object: np.ndarray


def object_cells(occupancy: np.ndarray, max_height_m: np.ndarray | None) -> np.ndarray:
    """(H, W) bool: occupied cells at least :data:`OBJECT_MIN_HEIGHT_M` above the ground
    (``max_height_m``: the (H, W) max-height layer); all occupied cells without it."""
    occupied = np.asarray(occupancy) > 0
    if max_height_m is None:
        return occupied
    return occupied & (np.asarray(max_height_m) >= OBJECT_MIN_HEIGHT_M)


def mean_flow_in_boxes(
    boxes: Boxes,
    flow_m: np.ndarray,
    occupancy: np.ndarray,
    spec: GridSpec,
    *,
    max_height_m: np.ndarray | None = None,
) -> BoxFlow:
    """Mean of (2, H, W) metric flow over each box's object cells (:func:`object_cells`;
    fallback: its occupied cells, then all its cells)."""
    if flow_m.shape != (2, *spec.shape) or occupancy.shape != spec.shape:
        raise ValueError(
            f"expected flow (2,{spec.size},{spec.size}) and occupancy {spec.shape}, got {flow_m.shape} and {occupancy.shape}"
        )
    if max_height_m is not None and np.shape(max_height_m) != spec.shape:
        raise ValueError(f"expected max height {spec.shape}, got {np.shape(max_height_m)}")
    tall = object_cells(occupancy, max_height_m) if max_height_m is not None else None
    k = len(boxes)
    mean, n, occ_used = np.zeros((k, 2)), np.zeros(k, np.int64), np.zeros(k, bool)
    obj_used = np.zeros(k, bool)
    for i in range(k):
        rows, cols = box_footprint_cells(
            boxes.centre_lidar[i, :2],
            boxes.size_lwh[i, 0],
            boxes.size_lwh[i, 1],
            boxes.yaw_rad[i],
            spec,
        )
        occupied = occupancy[rows, cols] > 0
        if tall is not None and tall[rows, cols].any():
            keep = tall[rows, cols]
            rows, cols, occ_used[i], obj_used[i] = rows[keep], cols[keep], True, True
        elif occupied.any():
            rows, cols, occ_used[i] = rows[occupied], cols[occupied], True
        n[i] = len(rows)
        if n[i]:
            mean[i] = flow_m[:, rows, cols].mean(axis=1)
    return BoxFlow(mean, n, occ_used, obj_used)


def boxes_on_grid(boxes: Boxes, spec: GridSpec) -> np.ndarray:
    """(K,) bool: the boxes whose centre lies on the grid, the only ones the pipeline
    propagates (KITTI labels reach 80 m, the grid 30 m)."""
    _, _, inside = spec.xy_to_index(np.asarray(boxes.centre_lidar)[:, :2])
    return inside


@dataclass(frozen=True)
class BoxSupport:
    """Why each of K frame-1 boxes is or is not propagated, and on how many cells.

    on_grid: (K,) bool (:func:`boxes_on_grid`); cells: (K,) footprint cells on the grid;
    occupied: (K,) of them holding reflections (the cells whose flow moves the box).
    """

    on_grid: np.ndarray
    cells: np.ndarray
    occupied: np.ndarray


def box_support(boxes: Boxes, occupancy: np.ndarray, spec: GridSpec) -> BoxSupport:
    """:class:`BoxSupport` of ``boxes`` on (H, W) ``occupancy`` (> 0 = occupied), with the
    footprint of :func:`mean_flow_in_boxes`."""
    k = len(boxes)
    cells, occupied = np.zeros(k, np.int64), np.zeros(k, np.int64)
    for i in range(k):
        rows, cols = box_footprint_cells(
            boxes.centre_lidar[i, :2], boxes.size_lwh[i, 0], boxes.size_lwh[i, 1],
            boxes.yaw_rad[i], spec,
        )  # fmt: skip
        cells[i] = len(rows)
        occupied[i] = int((occupancy[rows, cols] > 0).sum())
    return BoxSupport(boxes_on_grid(boxes, spec), cells, occupied)


def propagate_boxes(
    boxes_1: Boxes,
    flow_2_from_1_cells: np.ndarray,
    occupancy_1: np.ndarray,
    spec: GridSpec,
    *,
    yaw_delta_rad: float | np.ndarray = 0.0,
    max_height_1_m: np.ndarray | None = None,
) -> Boxes:
    """Frame-1 boxes moved into frame-2 lidar coordinates by their mean flow.

    Args:
        boxes_1: K boxes in the frame-1 lidar frame.
        flow_2_from_1_cells: (2, H, W) flow in cells (d_col, d_row) at frame-1 cells.
        occupancy_1: (H, W) frame-1 occupancy (> 0 = occupied).
        spec: the grid of both.
        yaw_delta_rad: scalar or (K,) added to every yaw (default 0: translation only).
        max_height_1_m: (H, W) frame-1 max-height layer (metres above the ground): the
            object's cells are its tall occupied cells (:func:`object_cells`); None: all
            its occupied cells.

    Returns:
        K boxes, same sizes, ids and classes, centres moved in x-y.
    """
    flow_m = flow_cells_to_metres(np.asarray(flow_2_from_1_cells, dtype=np.float64), spec.cell_m)
    moved = mean_flow_in_boxes(
        boxes_1, flow_m, np.asarray(occupancy_1), spec, max_height_m=max_height_1_m
    )
    centre = boxes_1.centre_lidar.astype(np.float64, copy=True)
    centre[:, :2] += moved.mean_m
    yaw = boxes_1.yaw_rad + np.broadcast_to(
        np.asarray(yaw_delta_rad, dtype=np.float64), boxes_1.yaw_rad.shape
    )
    return Boxes(centre, boxes_1.size_lwh, yaw, boxes_1.track_id, boxes_1.cls)


def zero_flow_cells(spec: GridSpec) -> np.ndarray:
    """(2, H, W) zeros: the "boxes not moved" baseline."""
    return np.zeros((2, *spec.shape))


def ego_motion_flow_cells(T_2_from_1: np.ndarray, spec: GridSpec) -> np.ndarray:
    """(2, H, W) flow in cells of the rigid motion alone: f(x1) = R x1 + t - x1 (top view).

    The "boxes moved by ego motion" baseline; pass ``yaw_delta_rad`` = the motion's yaw to
    :func:`propagate_boxes` to rotate them as well. (The rigid flow itself is
    :func:`flowcore.grid.gt.ego_flow_cells`.)
    """
    from flowcore.grid.gt import ego_flow_cells

    return ego_flow_cells(T_2_from_1, spec)


def tracking_iou(
    boxes_pred: Boxes, boxes_2: Boxes, *, classes: tuple[str, ...] | None = None
) -> tuple[float | None, np.ndarray]:
    """BEV IoU of propagated boxes with the frame-2 boxes of the same track.

    Only tracks present in both are scored; track id -1 and class ``DontCare`` never are.

    Args:
        boxes_pred: K propagated boxes (frame-2 lidar frame).
        boxes_2: frame-2 labelled boxes.
        classes: score only these classes (e.g. ``("Car", "Van")``); None = all.

    Returns:
        (mean IoU over scored boxes or None when none is, (K,) IoU per predicted box with
        NaN where the box is not scored).
    """
    for name, b in (("boxes_pred", boxes_pred), ("boxes_2", boxes_2)):
        ids = b.track_id[b.track_id >= 0]
        if len(np.unique(ids)) != len(ids):
            raise ValueError(f"{name} has a track id more than once: {sorted(ids.tolist())}")
    ious = np.full(len(boxes_pred), np.nan)
    scorable = (boxes_pred.track_id >= 0) & (boxes_pred.cls != "DontCare")
    if classes is not None:
        scorable &= np.isin(boxes_pred.cls, classes)
    target = {
        int(t): j for j, t in enumerate(boxes_2.track_id) if t >= 0 and boxes_2.cls[j] != "DontCare"
    }
    k = np.array(
        [i for i in np.flatnonzero(scorable) if int(boxes_pred.track_id[i]) in target], np.int64
    )
    if len(k) == 0:
        return None, ious
    j = np.array([target[int(boxes_pred.track_id[i])] for i in k], np.int64)
    ious[k] = bev_iou(boxes_pred.select(k), boxes_2.select(j))
    return float(ious[k].mean()), ious
