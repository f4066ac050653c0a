"""Camera appearance of the twin's surfaces: procedural textures fixed to the surfaces.

A colour is a pure function of the material, the hit point in the surface's own frame (the
map frame for the static world, the agent's box frame for an agent, so a texture rides
with its object and never with the camera), the surface normal in that frame, the
instance (agents get their own paint from a palette) and the pixel's footprint on the
surface. Nothing depends on the frame index or the camera pose otherwise.

Textures are value noise (hashed lattice values, smoothly interpolated) summed over
octaves, and periodic patterns (bricks, paving slabs, roof tiles, fence planks, window
panes) whose joints are drawn as lines. Both are band-limited by the footprint, as
mip-mapping does: an octave or a line pattern fades out when its wavelength drops below
four footprints (a pixel's width on the surface), so a far or grazing surface shows its
mean colour instead of aliasing into noise that changes from frame to frame.

Surface coordinates: horizontal surfaces (|n_z| >= 0.7) use (x, y); the others use
(distance along the horizontal tangent, z), so a wall of any heading has upright bricks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from flowcore.sim.materials import MATERIALS, material_array, texture_value

SHARED_TEXTURE = 0.3  # share of the lidar's reflectance jitter the camera shows

_U32 = np.uint32


def _hash01(seed: int, *coords: np.ndarray) -> np.ndarray:
    """Deterministic (N,) float32 in [0, 1) of integer lattice coordinates and a seed."""
    h = np.full(np.shape(coords[0]), _U32((seed * 0x9E3779B1 + 0x7F4A7C15) & 0xFFFFFFFF), _U32)
    for c, mult in zip(coords, (0x8DA6B343, 0xD8163841, 0xCB1AB31F), strict=False):
        h ^= np.asarray(c).astype(np.int64).astype(_U32) * _U32(mult)
        h ^= h >> _U32(13)
        h *= _U32(0x5BD1E995)
    h ^= h >> _U32(15)
    h *= _U32(0x27D4EB2D)
    h ^= h >> _U32(16)
    return (h >> _U32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _smooth(f: np.ndarray) -> np.ndarray:
    return f * f * (3.0 - 2.0 * f)


def noise2(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """2D value noise in [-1, 1] (unit lattice), float32."""
    ix, iy = np.floor(x), np.floor(y)
    fx, fy = _smooth((x - ix).astype(np.float32)), _smooth((y - iy).astype(np.float32))
    ix, iy = ix.astype(np.int64), iy.astype(np.int64)
    a = _hash01(seed, ix, iy)
    b = _hash01(seed, ix + 1, iy)
    c = _hash01(seed, ix, iy + 1)
    d = _hash01(seed, ix + 1, iy + 1)
    top = a + (b - a) * fx
    bottom = c + (d - c) * fx
    return (top + (bottom - top) * fy) * 2.0 - 1.0


def noise3(x: np.ndarray, y: np.ndarray, z: np.ndarray, seed: int) -> np.ndarray:
    """3D value noise in [-1, 1] (unit lattice), float32."""
    ix, iy, iz = np.floor(x), np.floor(y), np.floor(z)
    f = [_smooth((c - i).astype(np.float32)) for c, i in ((x, ix), (y, iy), (z, iz))]
    ix, iy, iz = ix.astype(np.int64), iy.astype(np.int64), iz.astype(np.int64)
    out = None
    for dz in (0, 1):
        plane = None
        for dy in (0, 1):
            a = _hash01(seed, ix, iy + dy, iz + dz)
            b = _hash01(seed, ix + 1, iy + dy, iz + dz)
            row = a + (b - a) * f[0]
            plane = row if plane is None else plane + (row - plane) * f[1]
        out = plane if out is None else out + (plane - out) * f[2]
    return out * 2.0 - 1.0


def band_weight(wavelength_m: float | np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
    """1 for a wavelength of at least 4 footprints, 0 below 2, linear between (float32)."""
    return np.clip(np.float32(0.5) * wavelength_m / footprint_m - np.float32(1.0), 0.0, 1.0)


def fbm(
    coords: tuple[np.ndarray, ...],
    seed: int,
    wavelengths_m: tuple[float, ...],
    footprint_m: np.ndarray,
    gain: float = 0.6,
) -> np.ndarray:
    """Band-limited sum of value-noise octaves in about [-1, 1] (2 or 3 coordinates)."""
    total = np.zeros(len(footprint_m), dtype=np.float32)
    norm = 0.0
    noise = noise2 if len(coords) == 2 else noise3
    for k, lam in enumerate(wavelengths_m):
        amp = gain**k
        norm += amp
        w = band_weight(lam, footprint_m)
        live = np.flatnonzero(w > 0)
        if not len(live):
            continue
        inv = 1.0 / lam
        n = noise(*(c[live] * inv for c in coords), seed * 131 + k)
        total[live] += np.float32(amp) * w[live] * n
    return total / np.float32(norm)


def joints(
    u: np.ndarray,
    v: np.ndarray,
    cell_uv: tuple[float, float],
    half_width_m: float,
    footprint_m: np.ndarray,
    *,
    row_offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A running-bond pattern of ``cell_uv`` cells with joints ``2 * half_width_m`` wide.

    Every other row is shifted by ``row_offset`` cells (0.5: bricks). Returns the joint
    coverage in [0, 1] (band-limited: the mean coverage where the cells are smaller than
    four footprints) and the integer cell indices (i along u, j along v).
    """
    cu, cv = cell_uv
    j = np.floor(v / cv)
    shift = row_offset * (j.astype(np.int64) & 1)
    su = u / cu + shift
    i = np.floor(su)
    du = np.minimum(su - i, i + 1.0 - su) * cu
    dv = np.minimum(v / cv - j, j + 1.0 - v / cv) * cv
    d = np.minimum(du, dv).astype(np.float32)
    half_fp = np.float32(0.5) * footprint_m
    edge = np.clip((np.float32(half_width_m) + half_fp - d) / np.maximum(2 * half_fp, 1e-6), 0, 1)
    mean = np.float32(min(1.0, 2 * half_width_m / cu + 2 * half_width_m / cv))
    w = band_weight(min(cu, cv), footprint_m)
    return mean + (edge - mean) * w, i.astype(np.int64), j.astype(np.int64)


def lines(
    x: np.ndarray, period_m: float, half_width_m: float, footprint_m: np.ndarray
) -> np.ndarray:
    """Coverage in [0, 1] of parallel lines across ``x`` every ``period_m`` (band-limited)."""
    f = x / period_m
    d = (np.abs(f - np.floor(f + 0.5)) * period_m).astype(np.float32)
    half_fp = np.float32(0.5) * footprint_m
    edge = np.clip((np.float32(half_width_m) + half_fp - d) / np.maximum(2 * half_fp, 1e-6), 0, 1)
    mean = np.float32(min(1.0, 2 * half_width_m / period_m))
    return mean + (edge - mean) * band_weight(period_m, footprint_m)


def _mix(a, b, t: np.ndarray) -> np.ndarray:
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    return a + (b - a) * np.asarray(t, np.float32)[:, None]


class Surface:
    """The hits of one material: coordinates in the surface's frame and the footprint.

    Attributes:
        name: the material's name.
        p: (N, 3) float64 points (map frame, or the agent's box frame).
        u, v: (N,) float64 surface coordinates (see the module docstring).
        footprint: (N,) float32 width of the pixel on the surface, m.
        instance: (N,) int64 instance id (0 static, track id + 1 for agents).
        base: (3,) float32 the material's mean colour.
    """

    def __init__(self, name, p, u, v, footprint, instance, base):
        self.name, self.p, self.u, self.v = name, p, u, v
        self.footprint, self.instance, self.base = footprint, instance, base

    def noise(self, seed: int, wavelengths: tuple[float, ...], gain: float = 0.6) -> np.ndarray:
        return fbm((self.u, self.v), seed, wavelengths, self.footprint, gain)

    def noise3(self, seed: int, wavelengths: tuple[float, ...], gain: float = 0.6) -> np.ndarray:
        return fbm(
            (self.p[:, 0], self.p[:, 1], self.p[:, 2]), seed, wavelengths, self.footprint, gain
        )

    def tone(self, amplitude: float, g: np.ndarray) -> np.ndarray:
        return self.base[None, :] * (1.0 + np.float32(amplitude) * g)[:, None]

    def palette(self, colours: tuple[tuple[int, int, int], ...], salt: int) -> np.ndarray:
        """(N, 3) one colour of ``colours`` per agent; the static world takes the first."""
        pick = (_hash01(salt, self.instance) * len(colours)).astype(np.int64)
        pick = np.where(self.instance > 0, np.minimum(pick, len(colours) - 1), 0)
        return np.asarray(colours, dtype=np.float32)[pick]


# ---- the materials -------------------------------------------------------------------


def _asphalt(s: Surface) -> np.ndarray:
    g = s.noise(1, (3.0, 0.9, 0.3, 0.1, 0.035, 0.012), gain=0.75)
    patches = s.noise(2, (9.0,))
    return s.tone(0.45, g + 0.35 * patches)


def _lane_paint(s: Surface) -> np.ndarray:
    return s.tone(0.10, s.noise(3, (0.4, 0.12, 0.04)))


def _curb(s: Surface) -> np.ndarray:
    j, _, _ = joints(s.u, s.v, (1.0, 10.0), 0.006, s.footprint)
    c = s.tone(0.18, s.noise(4, (0.5, 0.15, 0.05)))
    return _mix(c, (90, 88, 85), 0.8 * j)


def _sidewalk(s: Surface) -> np.ndarray:
    j, i, k = joints(s.u, s.v, (0.4, 0.4), 0.006, s.footprint, row_offset=0.5)
    slab = 0.16 * (_hash01(5, i, k) * 2.0 - 1.0)
    c = s.tone(0.20, s.noise(6, (0.5, 0.15, 0.05, 0.017)) + slab)
    return _mix(c, (85, 80, 75), 0.85 * j)


def _terrain(s: Surface) -> np.ndarray:
    g = s.noise(7, (4.0, 1.3, 0.45, 0.15, 0.05, 0.017), gain=0.7)
    dry = np.clip(0.5 + 0.9 * s.noise(8, (7.0, 2.5)), 0.0, 1.0)
    grass = _mix((62, 96, 40), (128, 122, 72), dry)
    return grass * (1.0 + 0.45 * g)[:, None]


def _plaster(s: Surface) -> np.ndarray:
    # each street gets its own facade colours: a slow variation over the town
    hue = s.noise3(9, (30.0,))
    tint = _mix((218, 200, 170), (175, 190, 205), np.clip(0.5 + 0.8 * hue, 0, 1))
    g = s.noise(10, (1.6, 0.5, 0.16, 0.05, 0.017))
    stains = np.clip(s.noise(11, (3.0,)), 0.0, 1.0)
    return tint * (1.0 + 0.22 * g - 0.15 * stains)[:, None]


def _brick(s: Surface) -> np.ndarray:
    j, i, k = joints(s.u, s.v, (0.24, 0.075), 0.006, s.footprint, row_offset=0.5)
    brick = 0.30 * (_hash01(12, i, k) * 2.0 - 1.0) * band_weight(0.075, s.footprint)
    c = s.tone(1.0, 0.12 * s.noise(13, (0.6, 0.08, 0.025)) + brick)
    return _mix(c, (190, 182, 170), 0.9 * j)


def _concrete(s: Surface) -> np.ndarray:
    j, _, _ = joints(s.u, s.v, (2.5, 1.25), 0.01, s.footprint)
    c = s.tone(0.22, s.noise(14, (2.0, 0.6, 0.2, 0.06, 0.02)))
    return _mix(c, (95, 95, 92), 0.7 * j)


def _glass(s: Surface) -> np.ndarray:
    # a blurred sky reflection fixed to the pane (not to the view: brightness constancy)
    sky = np.clip(0.5 + 0.7 * s.noise(15, (2.5, 0.8)), 0.0, 1.0)
    frame = np.maximum(lines(s.u, 0.6, 0.025, s.footprint), lines(s.v, 0.7, 0.025, s.footprint))
    c = _mix((40, 55, 75), (150, 170, 190), sky * 0.8)
    return _mix(c, (225, 225, 220), 0.9 * frame)


def _roof(s: Surface) -> np.ndarray:
    j, i, k = joints(s.u, s.v, (0.3, 0.22), 0.012, s.footprint, row_offset=0.5)
    tile = 0.15 * (_hash01(16, i, k) * 2.0 - 1.0)
    c = s.tone(0.2, s.noise(17, (1.0, 0.3, 0.1)) + tile)
    return _mix(c, (60, 35, 30), 0.7 * j)


def _wall_stone(s: Surface) -> np.ndarray:
    j, i, k = joints(s.u, s.v, (0.45, 0.22), 0.012, s.footprint, row_offset=0.37)
    stone = 0.22 * (_hash01(18, i, k) * 2.0 - 1.0)
    c = s.tone(0.25, s.noise(19, (0.4, 0.12, 0.04)) + stone)
    return _mix(c, (90, 88, 80), 0.8 * j)


def _fence_wood(s: Surface) -> np.ndarray:
    gap = lines(s.u, 0.12, 0.008, s.footprint)
    plank = (_hash01(20, np.floor(s.u / 0.12)) * 2.0 - 1.0) * 0.15
    grain = fbm((s.u * 8.0, s.v), 21, (0.8, 0.25, 0.08), s.footprint * 8.0)
    c = s.tone(0.3, grain + plank)
    return _mix(c, (40, 30, 20), 0.9 * gap)


def _metal(s: Surface) -> np.ndarray:
    return s.tone(0.15, s.noise(22, (0.8, 0.25, 0.08)))


def _sign_plate(s: Surface) -> np.ndarray:
    ring = lines(s.u, 0.7, 0.06, s.footprint)
    c = s.tone(0.05, s.noise(23, (0.2, 0.06)))
    return _mix(c, (200, 30, 30), ring)


def _bark(s: Surface) -> np.ndarray:
    g = fbm((s.u * 6.0, s.v), 24, (1.0, 0.35, 0.12), s.footprint * 6.0)
    return s.tone(0.45, g)


def _foliage(s: Surface) -> np.ndarray:
    g = s.noise3(25, (1.2, 0.4, 0.13, 0.045), gain=0.8)
    t = np.clip(0.5 + 0.9 * g, 0.0, 1.0)
    return _mix((30, 62, 28), (115, 150, 60), t)


def _hedge(s: Surface) -> np.ndarray:
    g = s.noise3(26, (0.6, 0.2, 0.07, 0.025), gain=0.8)
    t = np.clip(0.5 + 0.9 * g, 0.0, 1.0)
    return _mix((28, 60, 26), (90, 125, 50), t)


_PAINTS = {
    "car_paint_dark": ((28, 30, 36), (25, 40, 80), (30, 60, 40), (60, 62, 66), (70, 30, 35)),
    "car_paint_light": ((215, 215, 220), (175, 178, 182), (200, 190, 160), (140, 170, 200)),
    "car_paint_red": ((165, 25, 25), (200, 90, 20), (210, 180, 40), (100, 20, 30)),
}


def _car_paint(s: Surface) -> np.ndarray:
    name = s.name
    base = s.palette(_PAINTS[name], 27)
    # a two-tone body: a stripe along the flank at an instance's own height, and dirt
    z0 = -0.35 + 0.3 * _hash01(28, s.instance)
    stripe = np.clip(1.0 - np.abs(s.p[:, 2] - z0) / 0.07, 0.0, 1.0) * band_weight(0.14, s.footprint)
    dark = np.asarray(_PAINTS[name][0], np.float32).mean() < 80
    stripe_rgb = (235, 235, 230) if dark else (25, 25, 30)
    g = s.noise3(29, (1.0, 0.3, 0.1, 0.03), gain=0.7)
    c = base * (1.0 + 0.25 * g)[:, None] + np.float32(18.0) * g[:, None]
    return _mix(c, stripe_rgb, 0.85 * stripe)


def _car_glass(s: Surface) -> np.ndarray:
    t = np.clip(0.5 + s.p[:, 2] / 1.5 + 0.5 * s.noise3(30, (0.8, 0.25)), 0.0, 1.0)
    return _mix((25, 32, 40), (110, 125, 140), t)


def _licence_plate(s: Surface) -> np.ndarray:
    cell = np.floor(s.u / 0.045)
    char = (_hash01(31, cell, s.instance) > 0.35).astype(np.float32)
    bar = lines(s.u, 0.045, 0.009, s.footprint) * char
    return _mix(s.tone(0.05, s.noise(32, (0.1,))), (20, 20, 25), bar)


def _tyre(s: Surface) -> np.ndarray:
    return s.tone(0.5, s.noise3(33, (0.3, 0.1, 0.03)))


def _clothing(s: Surface) -> np.ndarray:
    base = s.palette(
        ((70, 70, 110), (150, 40, 40), (40, 90, 60), (200, 190, 170), (30, 30, 35), (180, 120, 40)),
        34,
    )
    period = 0.08 + 0.12 * _hash01(35, s.instance)
    f = s.p[:, 2] / period
    stripe = (np.abs(f - np.floor(f + 0.5)) < 0.25).astype(np.float32)
    stripe = 0.5 + (stripe - 0.5) * band_weight(period, s.footprint)
    g = s.noise3(36, (0.3, 0.1, 0.03))
    return base * (0.75 + 0.45 * stripe + 0.15 * g)[:, None]


def _skin(s: Surface) -> np.ndarray:
    return s.tone(0.08, s.noise3(37, (0.2, 0.06)))


SHADERS: dict[str, Callable[[Surface], np.ndarray]] = {
    "asphalt": _asphalt,
    "lane_paint": _lane_paint,
    "curb": _curb,
    "sidewalk": _sidewalk,
    "terrain": _terrain,
    "plaster": _plaster,
    "brick": _brick,
    "concrete": _concrete,
    "glass": _glass,
    "roof": _roof,
    "wall_stone": _wall_stone,
    "fence_wood": _fence_wood,
    "fence_metal": _metal,
    "pole_metal": _metal,
    "sign_plate": _sign_plate,
    "bark": _bark,
    "foliage": _foliage,
    "hedge": _hedge,
    "car_paint_dark": _car_paint,
    "car_paint_light": _car_paint,
    "car_paint_red": _car_paint,
    "car_glass": _car_glass,
    "licence_plate": _licence_plate,
    "tyre": _tyre,
    "clothing": _clothing,
    "skin": _skin,
    "bike_metal": _metal,
}


def surface_uv(p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) u, v surface coordinates of points ``p`` with unit normals ``n`` (same frame)."""
    flat = np.abs(n[:, 2]) >= 0.7
    h = np.hypot(n[:, 0], n[:, 1])
    h = np.where(h > 1e-9, h, 1.0)
    along = (-n[:, 1] * p[:, 0] + n[:, 0] * p[:, 1]) / h
    return np.where(flat, p[:, 0], along), np.where(flat, p[:, 1], p[:, 2])


def albedo(
    material: np.ndarray,
    p: np.ndarray,
    n: np.ndarray,
    footprint_m: np.ndarray,
    instance: np.ndarray,
) -> np.ndarray:
    """(N, 3) float32 surface colour (0..255, before lighting) of N hits.

    Args:
        material: (N,) material ids.
        p: (N, 3) float64 hit points in the surface's frame (map, or the agent's box frame).
        n: (N, 3) unit normals in the same frame.
        footprint_m: (N,) pixel width on the surface, m.
        instance: (N,) instance ids (0 static, track id + 1 for agents).
    """
    out = np.zeros((len(material), 3), dtype=np.float32)
    u, v = surface_uv(p, n)
    fp = np.asarray(footprint_m, dtype=np.float32)
    for m in np.unique(material):
        idx = np.flatnonzero(material == m)
        mat = MATERIALS[int(m)]
        s = Surface(
            mat.name,
            p[idx],
            u[idx],
            v[idx],
            fp[idx],
            instance[idx],
            np.asarray(mat.rgb, np.float32),
        )
        out[idx] = SHADERS[mat.name](s)
    # the static world also shows the lidar's reflectance texture (materials.texture_value),
    # faintly: a patch bright in the lidar is a little brighter in the camera too
    static = np.flatnonzero(np.asarray(instance) == 0)
    if len(static):
        m = np.asarray(material)[static]
        amp = SHARED_TEXTURE * material_array("reflectance_jitter")[m]
        w = band_weight(material_array("texture_scale_m")[m], fp[static])
        out[static] *= (1.0 + amp * w * texture_value(m, p[static])).astype(np.float32)[:, None]
    return out
