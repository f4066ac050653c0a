"""Grid geometry: metric lidar coordinates <-> continuous cell coordinates.

See :mod:`flowcore.conventions`. With ``half = extent_m / 2``:

    col = (half - y) / cell_m - 0.5        row = (half - x) / cell_m - 0.5

so cell (r, c) covers x in (half - (r+1) cell, half - r cell], y likewise, and its centre
sits at integer coordinates (c, r).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Cells per side a grid may have: 16,384^2 cells x 5 float32 layers is 5.4 GB per grid.
MAX_GRID_CELLS = 16384


@dataclass(frozen=True)
class GridSpec:
    """A square top-view grid centred on the sensor.

    Attributes:
        extent_m: side length in metres (paper: 60 m).
        cell_m: cell size in metres (paper: 0.15 m).
    """

    extent_m: float = 60.0
    cell_m: float = 0.15

    def __post_init__(self) -> None:
        for name in ("extent_m", "cell_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"{name} must be a number, got {v!r}")
            if not np.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
        if not (self.extent_m > 0 and self.cell_m > 0):
            raise ValueError(
                f"extent_m and cell_m must be positive, got {self.extent_m}, {self.cell_m}"
            )
        n = self.extent_m / self.cell_m
        if abs(n - round(n)) > 1e-6:
            raise ValueError(f"extent_m={self.extent_m} is not a multiple of cell_m={self.cell_m}")
        if n > MAX_GRID_CELLS:
            raise ValueError(
                f"extent_m / cell_m = {n:.0f} cells per side, more than the limit of "
                f"{MAX_GRID_CELLS} (the paper's grid has 400)"
            )

    @property
    def size(self) -> int:
        """Cells per side (H = W)."""
        return int(round(self.extent_m / self.cell_m))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.size, self.size)

    @property
    def half_m(self) -> float:
        return self.extent_m / 2.0

    def xy_to_colrow(self, xy_lidar: np.ndarray) -> np.ndarray:
        """(N, 2) metric x, y in the lidar frame -> (N, 2) continuous (col, row)."""
        xy = np.asarray(xy_lidar, dtype=np.float64)
        col = (self.half_m - xy[..., 1]) / self.cell_m - 0.5
        row = (self.half_m - xy[..., 0]) / self.cell_m - 0.5
        return np.stack([col, row], axis=-1)

    def colrow_to_xy(self, colrow: np.ndarray) -> np.ndarray:
        """(N, 2) continuous (col, row) -> (N, 2) metric x, y in the lidar frame."""
        cr = np.asarray(colrow, dtype=np.float64)
        x = self.half_m - (cr[..., 1] + 0.5) * self.cell_m
        y = self.half_m - (cr[..., 0] + 0.5) * self.cell_m
        return np.stack([x, y], axis=-1)

    def xy_to_index(self, xy_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 2) metric points -> (row, col) integer cells and a (N,) bool mask of points inside."""
        cr = self.xy_to_colrow(xy_lidar)
        col = np.floor(cr[..., 0] + 0.5).astype(np.int64)
        row = np.floor(cr[..., 1] + 0.5).astype(np.int64)
        inside = (row >= 0) & (row < self.size) & (col >= 0) & (col < self.size)
        return row, col, inside

    def xy_to_flat_index(
        self, x_lidar: np.ndarray, y_lidar: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per-scan cell lookup: (N,) x and (N,) y in metres -> (N,) flat index and (N,) inside.

        The flat index is ``row * size + col`` of exactly the cells of :meth:`xy_to_index`
        (``floor(c + 0.5)`` of the continuous coordinate is ``floor((half - y) / cell)``),
        without stacking the inputs and with in-place arithmetic: the grid map runs this per
        frame on ~122k points. It works in float64 even for float32 scans: KITTI stores
        millimetres, so with 0.15 m cells ~0.7 % of the points lie exactly on a cell
        boundary, and float32 arithmetic puts many of those in the neighbouring cell.
        Indices of points outside the grid are meaningless; select them with ``inside``.
        """
        x = np.asarray(x_lidar)
        y = np.asarray(y_lidar)
        if x.shape != y.shape or x.ndim != 1:
            raise ValueError(f"expected (N,) x and (N,) y, got {x.shape} and {y.shape}")
        f64 = np.float64
        n = self.size
        col = np.subtract(f64(self.half_m), y, dtype=f64)
        col /= f64(self.cell_m)
        np.floor(col, out=col)
        row = np.subtract(f64(self.half_m), x, dtype=f64)
        row /= f64(self.cell_m)
        np.floor(row, out=row)
        inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
        # row * n + col of an in-grid cell is an integer below 2**53: exact in float64
        row *= n
        row += col
        with np.errstate(invalid="ignore"):  # NaN / far points: not inside, index unused
            return row.astype(np.int64), inside

    def cell_centres_xy(self) -> np.ndarray:
        """(H, W, 2) metric x, y of every cell centre."""
        r, c = np.meshgrid(np.arange(self.size), np.arange(self.size), indexing="ij")
        return self.colrow_to_xy(np.stack([c, r], axis=-1).astype(np.float64))


def flow_cells_to_metres(flow_cells: np.ndarray, cell_m: float) -> np.ndarray:
    """Flow (..., 2, H, W) in cells (d_col, d_row) -> (..., 2, H, W) metric (dx, dy) in metres.

    Rows run along -x and columns along -y, so dx = -d_row * cell and dy = -d_col * cell.
    Works on numpy arrays and torch tensors alike.
    """
    d_col = flow_cells[..., 0, :, :]
    d_row = flow_cells[..., 1, :, :]
    return _stack_like(flow_cells, -d_row * cell_m, -d_col * cell_m)


def flow_metres_to_cells(flow_m: np.ndarray, cell_m: float) -> np.ndarray:
    """Inverse of :func:`flow_cells_to_metres`: (..., 2, H, W) (dx, dy) m -> (d_col, d_row) cells."""
    dx = flow_m[..., 0, :, :]
    dy = flow_m[..., 1, :, :]
    return _stack_like(flow_m, -dy / cell_m, -dx / cell_m)


def _stack_like(ref, a, b):
    if isinstance(ref, np.ndarray):
        return np.stack([a, b], axis=-3)
    import torch  # lazily: the spec is usable without torch

    return torch.stack([a, b], dim=-3)
