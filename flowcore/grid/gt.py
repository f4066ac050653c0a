"""Ground truth on the grid: scene flow, moving mask and validity from per-point truth, and
the rigid motion flow of a transform (paper Section V-A's f_motion).

Per-point truth comes from the synthetic twin (:class:`flowcore.frame.FrameGT`). Flow is
``flow_2_from_1`` in cells (channel 0 along columns, 1 along rows), sampled at frame-1
cells; the metric <-> cell conversion is :class:`~flowcore.grid.spec.GridSpec`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flowcore.conventions import invert_se3
from flowcore.frame import Frame
from flowcore.grid.spec import GridSpec, flow_metres_to_cells


@dataclass(frozen=True)
class GTConfig:
    """Attributes:
    moving_speed_mps: a point of an agent (instance id > 0) moves when its world speed
        exceeds this; 0.3 m/s is 3 cm per 10 Hz frame, a fifth of a cell.
    """

    moving_speed_mps: float = 0.3


# eq=False: fields are arrays, whose == is elementwise
@dataclass(frozen=True, eq=False)
class GridGT:
    """Ground truth of the pair (frame 1 -> frame 2) on frame 1's grid.

    Attributes:
        flow: (2, H, W) float32 ``flow_2_from_1`` in cells: per valid cell, the mean over its
            points of (continuous cell of the point's next position in frame 2's grid) -
            (continuous cell of the point); 0 where not valid.
        moving_mask: (H, W) float32, 1 = static, 0 = moving (DESIGN mask convention): 0 where
            more than half of the cell's points move; 1 where not valid.
        valid: (H, W) float32, 1 where the cell holds a point with a known next position.
        T_2_from_1: (4, 4) float64 ego motion, when frame 2 was given.
        ego_flow: (2, H, W) float32 :func:`rigid_flow_cells` of ``T_2_from_1`` at every
            cell (the true motion flow), when frame 2 was given.
        instance_id: (H, W) int32 per-cell instance: the most frequent
            :attr:`FrameGT.instance_id` among the cell's points that have a known next
            position (0 = static world, k > 0 = agent k; a tie goes to the smaller id);
            -1 where not valid. Added for the extraction's evaluation (flowcore.extract).
    """

    flow: np.ndarray
    moving_mask: np.ndarray
    valid: np.ndarray
    T_2_from_1: np.ndarray | None = None
    ego_flow: np.ndarray | None = None
    instance_id: np.ndarray | None = None


def rasterise_gt(
    frame_1: Frame,
    frame_2: Frame | None = None,
    spec: GridSpec = GridSpec(),
    *,
    config: GTConfig = GTConfig(),
) -> GridGT:
    """Per-cell ground truth of frame 1 from its per-point truth.

    Args:
        frame_1: a frame with ``gt`` (points (N, 4); instance ids (N,), world velocities
            (N, 3), next positions (N, 3) in frame 2's lidar frame, NaN when unknown).
        frame_2: the next frame; when given, its pose adds ``T_2_from_1`` and the ego
            motion flow. The scene flow itself needs only frame 1's ``points_next_lidar``.
        spec: the grid.
        config: the moving threshold.

    Raises:
        ValueError: frame 1 has no ground truth, or its arrays disagree in shape.
    """
    gt = frame_1.gt
    if gt is None:
        raise ValueError(
            f"frame {frame_1.index} has no ground truth (only the synthetic twin has it)"
        )
    pts = np.asarray(frame_1.points_lidar)
    n = len(pts)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"points_lidar must be (N, 4), got {pts.shape}")
    for name, arr, shape in (
        ("instance_id", gt.instance_id, (n,)),
        ("velocity_world", gt.velocity_world, (n, 3)),
        ("points_next_lidar", gt.points_next_lidar, (n, 3)),
    ):
        if np.shape(arr) != shape:
            raise ValueError(
                f"FrameGT.{name} has shape {np.shape(arr)}, expected {shape} for {n} points"
            )

    colrow_1 = spec.xy_to_colrow(pts[:, :2])
    colrow_2 = spec.xy_to_colrow(np.asarray(gt.points_next_lidar)[:, :2])
    # the same cell lookup as compute_grid, so ``valid`` matches the grid's occupancy
    flat, inside = spec.xy_to_flat_index(pts[:, 0], pts[:, 1])
    use = inside & np.isfinite(colrow_2).all(axis=1)
    flat = flat[use]
    d = (colrow_2 - colrow_1)[use]
    speed = np.linalg.norm(np.asarray(gt.velocity_world, dtype=np.float64)[use], axis=1)
    ids = np.asarray(gt.instance_id)[use]
    moving = (ids > 0) & (speed > config.moving_speed_mps)

    n_cells = spec.size * spec.size
    count = np.bincount(flat, minlength=n_cells)
    safe = np.maximum(count, 1)
    flow = np.stack(
        [
            np.bincount(flat, weights=d[:, 0], minlength=n_cells) / safe,
            np.bincount(flat, weights=d[:, 1], minlength=n_cells) / safe,
        ]
    )
    # majority vote; a tie counts as static
    n_moving = np.bincount(flat, weights=moving.astype(np.float64), minlength=n_cells)
    moving_cell = 2.0 * n_moving > count
    valid = count > 0

    T_2_from_1 = ego = None
    if (
        frame_2 is not None
        and frame_1.T_world_from_lidar is not None
        and frame_2.T_world_from_lidar is not None
    ):
        T_2_from_1 = invert_se3(frame_2.T_world_from_lidar) @ np.asarray(
            frame_1.T_world_from_lidar, np.float64
        )
        ego = ego_flow_cells(T_2_from_1, spec)
    return GridGT(
        flow=flow.reshape(2, *spec.shape).astype(np.float32),
        moving_mask=(~moving_cell).reshape(spec.shape).astype(np.float32),
        valid=valid.reshape(spec.shape).astype(np.float32),
        T_2_from_1=T_2_from_1,
        ego_flow=ego,
        instance_id=_majority_instance(flat, ids, n_cells).reshape(spec.shape),
    )


def rigid_flow_cells(R_2x2, t_2, spec: GridSpec):
    """Motion flow of a planar rigid transform at every cell centre, in cells.

    f(x) = R x + t - x (paper Section V-A) for the lidar-frame x, y of each cell centre of
    frame 1, with (R, t) the x-y part of T_2_from_1, converted to (d_col, d_row) cells.

    Args:
        R_2x2: (..., 2, 2) rotation, numpy array or torch tensor.
        t_2: (..., 2) translation in metres, same type and leading shape.
        spec: the grid.

    Returns:
        (..., 2, H, W) flow in cells, numpy float (the inputs' precision, at least float32)
        or a torch tensor on the inputs' device and dtype.
    """
    if R_2x2.shape[-2:] != (2, 2) or t_2.shape[-1:] != (2,) or R_2x2.shape[:-2] != t_2.shape[:-1]:
        raise ValueError(
            f"expected R (..., 2, 2) and t (..., 2), got {tuple(R_2x2.shape)} and {tuple(t_2.shape)}"
        )
    centres = _cell_centres_xy(spec)  # (H, W, 2), float64
    if isinstance(R_2x2, np.ndarray) and isinstance(t_2, np.ndarray):
        dtype = np.result_type(R_2x2.dtype, t_2.dtype, np.float32)
        xy = centres.astype(dtype, copy=False)
        A = R_2x2.astype(dtype) - np.eye(2, dtype=dtype)
        flow_m = np.einsum("...ij,hwj->...ihw", A, xy) + t_2.astype(dtype)[..., :, None, None]
        return flow_metres_to_cells(flow_m, spec.cell_m)
    import torch  # lazily: the numpy path must not need torch

    if not (isinstance(R_2x2, torch.Tensor) and isinstance(t_2, torch.Tensor)):
        raise TypeError(
            f"R and t must both be numpy arrays or both torch tensors, got {type(R_2x2)}, {type(t_2)}"
        )
    xy = torch.tensor(
        centres, dtype=R_2x2.dtype, device=R_2x2.device
    )  # a copy: centres are read-only
    A = R_2x2 - torch.eye(2, dtype=R_2x2.dtype, device=R_2x2.device)
    flow_m = torch.einsum("...ij,hwj->...ihw", A, xy) + t_2.to(R_2x2.dtype)[..., :, None, None]
    return flow_metres_to_cells(flow_m, spec.cell_m)


def ego_flow_cells(T_2_from_1: np.ndarray, spec: GridSpec) -> np.ndarray:
    """(4, 4) T_2_from_1 -> (2, H, W) float32 :func:`rigid_flow_cells` of its planar part.

    The planar part is the yaw of the rotation (so R stays a rotation when roll and pitch
    are not quite zero) and the x-y translation.
    """
    T = np.asarray(T_2_from_1, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_2_from_1 must be (4, 4), got {T.shape}")
    yaw = np.arctan2(T[1, 0], T[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    return rigid_flow_cells(R, T[:2, 3].copy(), spec).astype(np.float32)


@lru_cache(maxsize=8)
def _cell_centres_xy(spec: GridSpec) -> np.ndarray:
    centres = spec.cell_centres_xy()
    centres.setflags(write=False)
    return centres


def _majority_instance(flat: np.ndarray, ids: np.ndarray, n_cells: int) -> np.ndarray:
    """(n_cells,) int32 most frequent id per flat cell index (ties: smaller id), -1 if none.

    Sorting the (cell, id) pairs once finds the runs of equal pairs: O(N log N) for N
    points, no per-cell Python loop.
    """
    out = np.full(n_cells, -1, dtype=np.int32)
    if len(flat) == 0:
        return out
    order = np.lexsort((ids, flat))  # by cell, then by id
    cell, inst = flat[order], ids[order]
    start = np.flatnonzero(np.r_[True, (cell[1:] != cell[:-1]) | (inst[1:] != inst[:-1])])
    counts = np.diff(np.r_[start, len(cell)])
    run_cell, run_inst = cell[start], inst[start]
    # per cell: largest count first, then the smaller id; the first run of a cell wins
    best = np.lexsort((run_inst, -counts, run_cell))
    run_cell, run_inst = run_cell[best], run_inst[best]
    first = np.r_[True, run_cell[1:] != run_cell[:-1]]
    out[run_cell[first]] = run_inst[first]
    return out
