"""Multi-layer top-view grid maps of one scan (paper Section V, after Wirges et al. 2018).

Layers, in this order (raw metric values; :func:`flowcore.grid.normalise.normalise_layers`
scales them for the network):

=================  =========================================================  ==========
name               value of a cell                                            empty cell
=================  =========================================================  ==========
count              number of reflections in the cell                          0
min_height         lowest reflection's height above the cell's ground, m      0
max_height         highest reflection's height above the cell's ground, m     0
mean_intensity     mean KITTI reflectance of its reflections, 0..1            0
shadow_height      lowest laser ray height above ground over the cell, m >= 0  0
=================  =========================================================  ==========

"Empty" means no reflection for the first four and no ray over the cell (unobserved) for the
shadow; :attr:`GridMap.observed` tells an unobserved cell from one seen free down to the
ground. Heights may be negative (a reflection below the estimated ground).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.grid.config import GridConfig
from flowcore.grid.ground import estimate_ground_z
from flowcore.grid.shadow import cast_shadows
from flowcore.grid.spec import GridSpec

LAYER_NAMES: tuple[str, ...] = (
    "count",
    "min_height",
    "max_height",
    "mean_intensity",
    "shadow_height",
)


# eq=False: fields are arrays, whose == is elementwise
@dataclass(frozen=True, eq=False)
class GridMap:
    """The layers of one scan.

    Attributes:
        layers: (C, H, W) float32 raw layers in :data:`LAYER_NAMES` order (module docstring).
        layer_names: the C names.
        observed: (H, W) bool, True where a laser ray passes over or ends in the cell.
        ground_z_lidar: (H, W) float32 ground height used, lidar-frame z in m.
        spec: the grid geometry.
    """

    layers: np.ndarray
    layer_names: tuple[str, ...]
    observed: np.ndarray
    ground_z_lidar: np.ndarray
    spec: GridSpec

    def __post_init__(self) -> None:
        c = len(self.layer_names)
        if self.layers.shape != (c, *self.spec.shape):
            raise ValueError(
                f"GridMap.layers has shape {self.layers.shape}, expected {(c, *self.spec.shape)}"
            )
        for name in ("observed", "ground_z_lidar"):
            if getattr(self, name).shape != self.spec.shape:
                raise ValueError(
                    f"GridMap.{name} has shape {getattr(self, name).shape}, expected {self.spec.shape}"
                )

    def layer(self, name: str) -> np.ndarray:
        """(H, W) view of the layer called ``name``."""
        try:
            return self.layers[self.layer_names.index(name)]
        except ValueError:
            raise KeyError(f"no layer {name!r}; layers are {self.layer_names}") from None


def compute_grid(
    points_lidar: np.ndarray,
    spec: GridSpec = GridSpec(),
    *,
    config: GridConfig = GridConfig(),
) -> GridMap:
    """Grid map of one scan.

    Args:
        points_lidar: (N, 4) x, y, z (lidar frame, m) and reflectance (0..1); float32
            preferred (other dtypes are converted). Rows with a non-finite value are
            dropped; points outside the grid add nothing to the per-cell layers but their
            rays still shade the cells they pass over.
        spec: the grid (default 60 m, 0.15 m cells: 400 x 400).
        config: ground and shadow settings.

    Returns:
        The :class:`GridMap`; an empty scan gives all-zero layers.

    Raises:
        ValueError: ``points_lidar`` is not (N, 4).
    """
    pts = np.asarray(points_lidar)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"points_lidar must be (N, 4) x, y, z, intensity, got {pts.shape}")
    pts = pts.astype(np.float32, copy=False)
    # the sum is finite exactly when every value is (or it overflowed: then the exact
    # test runs too); much cheaper than the exact test on every frame
    if not np.isfinite(pts.sum()):
        pts = pts[np.isfinite(pts).all(axis=1)]
    # x and y are read five times each below: contiguous copies pay for themselves
    x, y = pts[:, 0].copy(), pts[:, 1].copy()
    z, intensity = pts[:, 2], pts[:, 3]
    n_cells = spec.size * spec.size

    flat, inside = spec.xy_to_flat_index(x, y)
    # points outside the grid go to one extra bin that is dropped: cheaper than
    # compressing four arrays
    np.copyto(flat, n_cells, where=~inside)
    count = np.bincount(flat, minlength=n_cells + 1)[:n_cells]
    # float32 add.at: 40 % cheaper than bincount's float64 weights, exact enough for means
    intensity_sum = np.zeros(n_cells + 1, dtype=np.float32)
    np.add.at(intensity_sum, flat, intensity)
    z_min = np.full(n_cells + 1, np.inf, dtype=np.float32)
    np.minimum.at(z_min, flat, z)
    z_max = np.full(n_cells + 1, -np.inf, dtype=np.float32)
    np.maximum.at(z_max, flat, z)

    ground = estimate_ground_z(z_min[:n_cells].reshape(spec.shape), spec, config=config.ground)
    # empty + fill rather than zeros: malloc can reuse the last frame's freed memory where
    # calloc hands out fresh pages (a page fault each on first write; 0.5 ms measured)
    layers = np.empty((len(LAYER_NAMES), n_cells), dtype=np.float32)
    layers[:4] = 0.0
    _, observed = cast_shadows(
        x, y, z, ground, spec, config=config.shadow, out=layers[4].reshape(spec.shape)
    )
    # about 10 % of the cells hold points: fill only those (the rest is the documented 0)
    occupied = np.flatnonzero(count > 0)  # a bool scan is twice as fast as an int64 one
    ground_occupied = ground.reshape(-1)[occupied]
    n_occupied = count[occupied]
    layers[0, occupied] = n_occupied
    layers[1, occupied] = z_min[occupied] - ground_occupied
    layers[2, occupied] = z_max[occupied] - ground_occupied
    layers[3, occupied] = intensity_sum[occupied] / n_occupied
    layers = layers.reshape(len(LAYER_NAMES), *spec.shape)
    return GridMap(
        layers=layers, layer_names=LAYER_NAMES, observed=observed, ground_z_lidar=ground, spec=spec
    )
