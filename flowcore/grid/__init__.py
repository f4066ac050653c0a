"""Multi-layer top-view grid maps (paper Section V): layers, ground, shadows, ground truth.

``compute_grid(points_lidar, spec, config=...)`` -> :class:`GridMap`; the network's input
scale is :func:`normalise_layers`; per-cell ground truth and the rigid motion flow are in
:mod:`flowcore.grid.gt`; images of layers in :mod:`flowcore.grid.render`.
"""

from flowcore.grid.config import GridConfig, GroundConfig, NormaliseConfig, ShadowConfig
from flowcore.grid.layers import LAYER_NAMES, GridMap, compute_grid
from flowcore.grid.normalise import normalise_layers
from flowcore.grid.spec import GridSpec

__all__ = [
    "LAYER_NAMES",
    "GridConfig",
    "GridMap",
    "GridSpec",
    "GroundConfig",
    "NormaliseConfig",
    "ShadowConfig",
    "compute_grid",
    "normalise_layers",
]
