"""A moving cluster's own motion, found by registering its cells (issue 16; after ICP-Flow).

The classical flow the teacher started from (DIS) fails on some movers: on a car that
drives with the ego (its cells barely move on the grid while the world moves 5-8 cells),
coarse-to-fine DIS follows the background, and its residual calls the car static. Here a
cluster of frame-a cells is registered on its own: every integer shift ``d`` (cells,
col / row) within ``radius`` of the ego motion's landing is scored by how well frame b's
heights there explain the cluster's heights,

    cost(d) = mean_i min(|a(x_i) - b(x_i + ego(x_i) + d)|, cap)

(an empty landing cell reads 0, so it costs the cell's own height), and the best shift is
refined to sub-cell by a parabola through its neighbours on each axis. A translation per
cluster: the movers of a 0.1 s frame turn by a degree or two at most.

Pure numpy; no ground truth is read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClusterShift:
    """The registration of one cluster.

    shift: (2,) float cells (d_col, d_row), the cluster's motion beyond the ego flow;
    cost: mean cost at ``shift`` (u8 height units); cost_ego: at shift 0 (the ego motion
    alone); agree: share of the cluster's cells whose cost at the best integer shift is
    within the tolerance; ambiguous: a shift more than 2 cells from the best costs within
    ``ambiguity`` of it (a uniform object slides along itself)."""

    shift: np.ndarray
    cost: float
    cost_ego: float
    agree: float
    ambiguous: bool


def _parabola_offset(c_minus: float, c0: float, c_plus: float) -> float:
    """Sub-cell offset in [-0.5, 0.5] of the minimum of the parabola through 3 costs."""
    den = c_minus - 2.0 * c0 + c_plus
    if den <= 1e-9:
        return 0.0
    return float(np.clip(0.5 * (c_minus - c_plus) / den, -0.5, 0.5))


def register_cluster(
    image_a: np.ndarray,
    image_b: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    ego_colrow: np.ndarray,
    *,
    radius: int,
    tol_u8: float,
    cap_u8: float = 85.0,
    ambiguity: float = 0.05,
) -> ClusterShift:
    """Register the cluster's cells (``rows``, ``cols``: (N,) int) of ``image_a`` on
    ``image_b`` (both (H, W) uint8 max heights, 0 = empty), starting from the ego flow at
    those cells, ``ego_colrow`` (2, N) float cells. ``tol_u8``: a cell agrees when its
    cost is within this; ``cap_u8``: a cell's cost is capped here (1 m at the default
    3 m scale), so one tall neighbour cannot outvote the rest."""
    if len(rows) == 0:
        raise ValueError("register_cluster needs at least one cell")
    h, w = image_b.shape
    offs = np.arange(-radius, radius + 1)
    d_row, d_col = np.meshgrid(offs, offs, indexing="ij")  # (n, n): [row shift, col shift]
    d_col, d_row = d_col.ravel(), d_row.ravel()
    land_c = np.floor(cols + ego_colrow[0] + 0.5).astype(np.int64)
    land_r = np.floor(rows + ego_colrow[1] + 0.5).astype(np.int64)
    pc = land_c[None, :] + d_col[:, None]  # (S, N)
    pr = land_r[None, :] + d_row[:, None]
    inside = (pc >= 0) & (pc < w) & (pr >= 0) & (pr < h)
    hb = np.zeros(pc.shape, np.float32)
    hb[inside] = image_b[pr[inside], pc[inside]]
    ha = image_a[rows, cols].astype(np.float32)[None, :]
    per_cell = np.minimum(np.abs(ha - hb), cap_u8)
    cost = per_cell.mean(axis=1)  # (S,)
    n = 2 * radius + 1
    grid = cost.reshape(n, n)
    best = int(np.argmin(cost))
    br, bc = divmod(best, n)
    sub_r = (
        _parabola_offset(grid[br - 1, bc], grid[br, bc], grid[br + 1, bc])
        if 0 < br < n - 1
        else 0.0
    )
    sub_c = (
        _parabola_offset(grid[br, bc - 1], grid[br, bc], grid[br, bc + 1])
        if 0 < bc < n - 1
        else 0.0
    )
    shift = np.array([offs[bc] + sub_c, offs[br] + sub_r], np.float32)
    far = (np.abs(d_col - offs[bc]) > 2) | (np.abs(d_row - offs[br]) > 2)
    c_best = float(cost[best])
    ambiguous = bool(far.any() and cost[far].min() <= c_best + ambiguity * max(c_best, 1.0) + 1e-6)
    return ClusterShift(
        shift=shift,
        cost=c_best,
        cost_ego=float(grid[radius, radius]),
        agree=float((per_cell[best] <= tol_u8).mean()),
        ambiguous=ambiguous,
    )
