"""Settings of the grid map computation, one frozen dataclass per concern.

The geometry (extent, cell size) lives in :class:`flowcore.grid.spec.GridSpec`; these are
the choices made *inside* the map: how the ground is found, how the shadows are cast, and
how raw metric layers are scaled for the network.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from flowcore.conventions import LIDAR_HEIGHT_M


@dataclass(frozen=True)
class GroundConfig:
    """Ground height estimate (docs/grid.md, "Ground"; :mod:`flowcore.grid.ground`).

    Attributes:
        method: ``"tiles"``: a robust low percentile of the per-cell minimum z in square
            tiles, held to a plane fitted to the tiles near it, interpolated to cells
            (handles slopes and a pitching car); ``"flat"``: the plane z = -sensor_height_m.
        sensor_height_m: sensor height above the road; the first plane is z = -this.
        tile_m: tile side in metres (rounded to whole cells).
        percentile: percentile (0-100) of the occupied cells' minimum z taken per tile.
        min_cells: occupied cells a tile needs for an estimate of its own.
        bands_m: the narrowing height bands around the current plane from which the next
            plane is fitted; tiles within the last one keep their own estimate.
        max_slope: largest slope (rise / run) of the fitted plane.
    """

    method: Literal["tiles", "flat"] = "tiles"
    sensor_height_m: float = LIDAR_HEIGHT_M
    tile_m: float = 3.0
    percentile: float = 10.0
    min_cells: int = 8
    bands_m: tuple[float, ...] = (1.0, 0.5, 0.3)
    max_slope: float = 0.1

    def __post_init__(self) -> None:
        if self.method not in ("tiles", "flat"):
            raise ValueError(f"GroundConfig.method must be 'tiles' or 'flat', got {self.method!r}")
        if not (0.0 <= self.percentile <= 100.0):
            raise ValueError(f"GroundConfig.percentile must be in [0, 100], got {self.percentile}")
        if not self.bands_m or min(self.bands_m) <= 0:
            raise ValueError(f"GroundConfig.bands_m must be positive, got {self.bands_m}")
        if self.tile_m <= 0 or self.min_cells < 1 or self.max_slope < 0:
            raise ValueError(f"invalid GroundConfig {self}")


@dataclass(frozen=True)
class ShadowConfig:
    """Polar ray casting of the shadow layer (docs/grid.md, "Shadow").

    Attributes:
        azimuth_bins: rays are grouped into this many equal azimuth sectors. 1200 (0.3 deg)
            is the width of a 0.15 m cell at 29 m (the grid's inscribed radius) and holds
            ~1.6 returns per laser of the HDL-64E (~0.19 deg steps at 10 Hz). Every cell
            takes all sectors its square covers, so finer sectors only make rays thinner;
            coarser ones widen them at the far corners (2 cells at 42 m for 600).
        range_bin_m: radial step of the sweep; ``None`` = the cell size.
        min_range_m: rays to points closer than this (horizontally) are ignored: their
            slope z / r is ill-conditioned and they lie on the ego vehicle.
    """

    azimuth_bins: int = 1200
    range_bin_m: float | None = None
    min_range_m: float = 1.0

    def __post_init__(self) -> None:
        if self.azimuth_bins < 1 or (self.range_bin_m is not None and self.range_bin_m <= 0):
            raise ValueError(f"invalid ShadowConfig {self}")
        if self.min_range_m <= 0:
            raise ValueError(f"ShadowConfig.min_range_m must be positive, got {self.min_range_m}")


@dataclass(frozen=True)
class GridConfig:
    """Everything :func:`flowcore.grid.layers.compute_grid` decides besides the geometry."""

    ground: GroundConfig = field(default_factory=GroundConfig)
    shadow: ShadowConfig = field(default_factory=ShadowConfig)


@dataclass(frozen=True)
class NormaliseConfig:
    """How :func:`flowcore.grid.normalise.normalise_layers` scales raw layers for the network.

    Attributes:
        count_ref: reflection count mapped to 1 by ``log1p(count) / log1p(count_ref)``
            (counts are heavy-tailed: next to the car a cell holds hundreds of points, at 40 m one).
        height_scale_m: heights above ground are divided by this (then clipped to [-1, 1]).
        shadow_scale_m: shadow heights are encoded as ``observed * (1 - h / scale)``,
            clipped to [0, 1]: 1 = seen free down to the ground, 0 = never seen.
    """

    count_ref: float = 32.0
    height_scale_m: float = 3.0
    shadow_scale_m: float = 3.0

    def __post_init__(self) -> None:
        if self.count_ref <= 0 or self.height_scale_m <= 0 or self.shadow_scale_m <= 0:
            raise ValueError(f"invalid NormaliseConfig {self}")
