"""Surface materials of the twin's world: lidar reflectance and camera appearance in one table.

Every face of the world and of every agent carries an index into :data:`MATERIALS`. The
lidar reads ``reflectance`` (KITTI intensity units, 0..1), ``range_noise_m`` (extra range
scatter), ``dropout`` (glass and dark paint lose returns) and the penetration fields
(foliage is porous and window glass transparent: a beam goes on and returns from behind); a camera renderer reads ``rgb`` and the texture fields. Both read
:func:`texture_value`, so a patch that is bright in the camera is bright in the lidar too.

Reflectances follow what the real KITTI scans show: asphalt 0.1-0.3, lane paint and
licence plates high, vegetation 0.2-0.5, retro-reflective sign plates near 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Material:
    """Appearance of one surface type.

    Attributes:
        name: unique key.
        reflectance: mean lidar intensity at normal incidence, 0..1 (KITTI units).
        reflectance_jitter: relative amplitude of the spatial texture on the reflectance.
        rgb: mean camera colour, 0..255.
        texture_scale_m: size of the texture's cells, m (paving stones, bricks, leaves).
        range_noise_m: range scatter added to the sensor's own, m (1 sigma).
        dropout: probability that a return from this surface is lost, before angle terms.
        p_penetration: probability that the beam goes on into or through the surface
            (foliage, window glass) and returns from behind it.
        penetration_m: mean of the exponential extra range of such a return, m.
    """

    name: str
    reflectance: float
    reflectance_jitter: float
    rgb: tuple[int, int, int]
    texture_scale_m: float
    range_noise_m: float = 0.0
    dropout: float = 0.0
    p_penetration: float = 0.0
    penetration_m: float = 0.0


MATERIALS: tuple[Material, ...] = (
    Material("asphalt", 0.29, 0.30, (78, 78, 82), 0.5),
    Material("lane_paint", 0.62, 0.10, (230, 230, 225), 0.3),
    Material("curb", 0.36, 0.15, (165, 163, 158), 0.4),
    Material("sidewalk", 0.32, 0.20, (150, 140, 130), 0.3),
    Material("terrain", 0.33, 0.35, (96, 110, 66), 1.0, 0.01),
    Material("plaster", 0.38, 0.35, (205, 195, 175), 1.5),
    Material("brick", 0.33, 0.25, (150, 75, 55), 0.3),
    Material("concrete", 0.35, 0.30, (160, 160, 155), 1.0),
    Material("glass", 0.12, 0.40, (60, 80, 100), 1.0, 0.0, 0.3, 0.5, 0.8),
    Material("roof", 0.25, 0.20, (120, 60, 50), 0.5),
    Material("wall_stone", 0.34, 0.25, (140, 135, 120), 0.4),
    Material("fence_wood", 0.30, 0.25, (120, 90, 60), 0.2),
    Material("fence_metal", 0.45, 0.15, (90, 95, 95), 0.5),
    Material("pole_metal", 0.42, 0.15, (110, 115, 115), 0.5),
    Material("sign_plate", 0.95, 0.03, (240, 240, 240), 0.5),
    Material("bark", 0.26, 0.25, (80, 60, 40), 0.2, 0.01),
    Material("foliage", 0.38, 0.40, (60, 100, 45), 0.4, 0.04, 0.04, 0.8, 0.4),
    Material("hedge", 0.34, 0.35, (50, 90, 40), 0.3, 0.03, 0.02, 0.7, 0.2),
    Material("car_paint_dark", 0.06, 0.50, (30, 32, 38), 1.0, 0.0, 0.05),
    Material("car_paint_light", 0.45, 0.15, (200, 200, 205), 1.0),
    Material("car_paint_red", 0.30, 0.15, (160, 25, 25), 1.0),
    Material("car_glass", 0.05, 0.40, (35, 45, 55), 1.0, 0.0, 0.25),
    Material("licence_plate", 0.85, 0.05, (235, 235, 235), 0.2),
    Material("tyre", 0.04, 0.30, (20, 20, 20), 0.3, 0.0, 0.05),
    Material("clothing", 0.25, 0.40, (70, 70, 110), 0.3),
    Material("skin", 0.40, 0.10, (215, 170, 140), 0.2),
    Material("bike_metal", 0.38, 0.15, (120, 120, 130), 0.2),
)

MATERIAL_ID: dict[str, int] = {m.name: i for i, m in enumerate(MATERIALS)}
CAR_PAINTS = ("car_paint_dark", "car_paint_light", "car_paint_red")


def material_array(field: str) -> np.ndarray:
    """(M,) float64 of one numeric material field, indexed by material id."""
    return np.array([getattr(m, field) for m in MATERIALS], dtype=np.float64)


def texture_value(material_id: np.ndarray, points_map: np.ndarray) -> np.ndarray:
    """Deterministic texture in [-1, 1] of surface points, fixed to the world.

    A hash of the point's cell (cells of the material's ``texture_scale_m``) and the
    material, so the same patch of road has the same brightness in every frame, as a real
    surface has, and a flow estimator can match it.

    Args:
        material_id: (N,) int material ids.
        points_map: (N, 3) points in the map frame, m.

    Returns:
        (N,) float64 in [-1, 1].
    """
    scale = material_array("texture_scale_m")[material_id]
    cells = np.floor(np.asarray(points_map, dtype=np.float64) / scale[:, None]).astype(np.int64)
    # 64-bit multiplicative hashing of the integer cell (constants from splitmix64)
    h = np.asarray(material_id, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    for k in range(3):
        h ^= cells[:, k].astype(np.uint64) * np.uint64(0xBF58476D1CE4E5B9 + 2 * k)
        h ^= h >> np.uint64(31)
        h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(29)
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53) * 2.0 - 1.0
