"""The Velodyne HDL-64E as KITTI mounted it: beam pattern, ego-body shadow, return model.

Beams: 64 lasers in two blocks, the upper denser (32 beams 0.34 deg apart) than the lower
(32 beams 0.49 deg apart), 2000 azimuth steps of 0.18 deg per revolution (the real KITTI
scans show 0.1795 deg), so 128,000 rays from one origin 1.73 m above the road. The data
sheet gives +2 to -24.8 deg; the elevations here, +2.9 to -7.6 and -8.1 to -23.2 deg, are
those the real KITTI scans show seen from the sensor origin (per-laser medians over the
scan order), because the twin casts every beam from that one origin while the real lasers
sit a few centimetres apart. Ego motion during the 0.1 s sweep is ignored: every
ray of a scan leaves from the pose of its frame.

The sensor's own car hides the lowest beams behind and in front of it (the real scans
lose about 4 % of their points there); two boxes in the lidar frame stand for the roof
edge and the bonnet, fitted to the sectors missing in the real scans.

Returns: range noise (2 cm, plus the surface's own scatter); intensity from the
material's reflectance and texture, falling only at grazing incidence (the real road
keeps its 0.3 out to 20 m); dropout when the received power, reflectance * cos / r^2,
nears the detection threshold (the real road fades beyond about 30 m, walls do not),
plus a small base rate and the material's own (glass, dark paint).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flowcore.sim.materials import material_array, texture_value


@dataclass(frozen=True)
class LidarConfig:
    """HDL-64E beam pattern and return model (defaults: KITTI's sensor)."""

    upper_deg: tuple[float, float] = (2.9, -7.6)
    lower_deg: tuple[float, float] = (-8.1, -23.2)
    beams_per_block: int = 32
    azimuth_steps: int = 2000
    max_range_m: float = 120.0
    min_range_m: float = 0.9
    range_noise_m: float = 0.02
    intensity_noise: float = 0.045
    grazing_cos: float = 0.08  # below this cos(incidence) the intensity falls as (cos / c)^g
    grazing_gamma: float = 0.6
    dropout_base: float = 0.005
    power_threshold: float = 2e-5  # reflectance * cos / r^2 at which half the returns are lost
    power_softness: float = 0.6  # width of the detection sigmoid in log power
    # ego-body shadow boxes, lidar frame: (x0, y0, z0, x1, y1, z1)
    body_boxes: tuple[tuple[float, ...], ...] = (
        (-2.5, -0.9, -1.6, -0.6, 0.9, -0.78),  # roof edge and boot, behind the sensor
        (1.2, -0.45, -1.6, 2.3, 0.45, -0.9),  # bonnet, in front
    )

    @property
    def n_rays(self) -> int:
        return 2 * self.beams_per_block * self.azimuth_steps


@lru_cache(maxsize=4)
def beam_elevations_deg(config: LidarConfig) -> np.ndarray:
    """(64,) elevation of each laser, top first."""
    n = config.beams_per_block
    return np.concatenate([np.linspace(*config.upper_deg, n), np.linspace(*config.lower_deg, n)])


@lru_cache(maxsize=4)
def ray_directions(config: LidarConfig) -> tuple[np.ndarray, np.ndarray]:
    """(R, 3) float64 unit directions in the lidar frame (ring-major, azimuth from -pi) and (R,) ring."""
    el = np.radians(beam_elevations_deg(config))
    az = -np.pi + (np.arange(config.azimuth_steps) + 0.5) * 2 * np.pi / config.azimuth_steps
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    ring = np.repeat(np.arange(len(el)), config.azimuth_steps)
    d.setflags(write=False)
    ring.setflags(write=False)
    return d, ring


@lru_cache(maxsize=4)
def ray_directions32(config: LidarConfig) -> np.ndarray:
    """(R, 3) float32 copy of :func:`ray_directions` (what Embree and the scan use)."""
    d = ray_directions(config)[0].astype(np.float32)
    d.setflags(write=False)
    return d


@lru_cache(maxsize=4)
def cast_limit(config: LidarConfig) -> np.ndarray:
    """(R,) float32 farthest accepted hit per ray: the ego body or the maximum range."""
    lim = np.minimum(body_range(config), np.float32(config.max_range_m)).astype(np.float32)
    lim.setflags(write=False)
    return lim


@lru_cache(maxsize=4)
def body_range(config: LidarConfig) -> np.ndarray:
    """(R,) float32 range at which each ray meets the ego body (inf where it does not)."""
    d, _ = ray_directions(config)
    out = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for b in config.body_boxes:
            lo, hi = np.array(b[:3]), np.array(b[3:])
            t0, t1 = lo / d, hi / d  # slab test from the origin
            near = np.nanmax(np.minimum(t0, t1), axis=1)
            far = np.nanmin(np.maximum(t0, t1), axis=1)
            hit = (far >= near) & (far > 0)
            out = np.where(hit, np.minimum(out, np.maximum(near, 0.0)), out)
    out = out.astype(np.float32)
    out.setflags(write=False)
    return out


def returns(
    material: np.ndarray,
    cos_incidence: np.ndarray,
    range_m: np.ndarray,
    points_map: np.ndarray,
    rng: np.random.Generator,
    config: LidarConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which hits return, with what range and intensity.

    Args:
        material: (N,) material id of each hit.
        cos_incidence: (N,) |cos| of the angle between beam and surface normal.
        range_m: (N,) exact range, m.
        points_map: (N, 3) exact hit points in the map frame (for the surface texture).

    Returns:
        keep (N,) bool, noisy range (N,) float64, intensity (N,) float32 in [0, 1] (0.01 steps).
    """
    n = len(material)
    refl = material_array("reflectance")[material]
    jitter = material_array("reflectance_jitter")[material]
    intensity = refl * (1.0 + jitter * texture_value(material, points_map))
    grazing = np.flatnonzero(cos_incidence < config.grazing_cos)  # few: the far road
    intensity[grazing] *= (cos_incidence[grazing] / config.grazing_cos) ** config.grazing_gamma
    intensity += config.intensity_noise * rng.standard_normal(n, dtype=np.float32)
    np.clip(intensity, 0.0, 1.0, out=intensity)
    intensity = np.rint(intensity * 100.0) / 100.0  # KITTI stores 0.01 steps
    p_drop = config.dropout_base + material_array("dropout")[material]
    # detection: a sigmoid in log received power; above 30x the threshold it loses < 0.4 %
    power = refl * cos_incidence / np.maximum(range_m, 1.0) ** 2
    weak = np.flatnonzero(power < 30.0 * config.power_threshold)
    ratio = config.power_threshold / np.maximum(power[weak], 1e-12)
    p_drop[weak] += 1.0 - 1.0 / (1.0 + ratio ** (1.0 / config.power_softness))
    keep = rng.random(n, dtype=np.float32) >= p_drop
    sigma = config.range_noise_m + material_array("range_noise_m")[material]
    # clipped at 3 sigma: an agent's points then stay inside its labelled box (see shapes)
    noisy = range_m + sigma * np.clip(rng.standard_normal(n, dtype=np.float32), -3.0, 3.0)
    through = np.flatnonzero(
        rng.random(n, dtype=np.float32) < material_array("p_penetration")[material]
    )
    noisy[through] += (
        rng.exponential(1.0, len(through)) * material_array("penetration_m")[material[through]]
    )
    keep &= (noisy > config.min_range_m) & (noisy < config.max_range_m)
    return keep, noisy, intensity.astype(np.float32)
