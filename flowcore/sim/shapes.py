"""The meshes of the static things in the twin, each in its own local frame.

Static objects stand on z = 0 of their frame with x along the road; agents' meshes are in
:mod:`flowcore.sim.agent_shapes`.
"""

from __future__ import annotations

import numpy as np

from flowcore.sim.agent_shapes import car
from flowcore.sim.materials import MATERIAL_ID
from flowcore.sim.meshes import TriMesh, blob, box, boxes, prism, quads

_GLASS = MATERIAL_ID["glass"]


# the four walls of a building: (outward normal, along-wall direction)
_SIDES = (((0, -1), (1, 0)), ((0, 1), (-1, 0)), ((1, 0), (0, 1)), ((-1, 0), (0, -1)))
_CONCRETE, _RAIL = MATERIAL_ID["concrete"], MATERIAL_ID["fence_metal"]


def _wall_boxes(
    side: int, half: tuple[float, float], u: np.ndarray, v: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Boxes given in a wall's frame (u along it, v out of it, z up; each (B, 2) ranges) as
    (B, 3) lo and hi corners in the building frame."""
    (nx, ny), (tx, ty) = _SIDES[side]
    x = nx * half[0] + tx * u[:, :, None] + nx * v[:, None, :]  # (B, 2, 2) over the u, v ends
    y = ny * half[1] + ty * u[:, :, None] + ny * v[:, None, :]
    lo = np.column_stack([x.min(axis=(1, 2)), y.min(axis=(1, 2)), z[:, 0]])
    hi = np.column_stack([x.max(axis=(1, 2)), y.max(axis=(1, 2)), z[:, 1]])
    return lo, hi


def _facade(length: float, depth: float, height: float, rng: np.random.Generator) -> TriMesh:
    """Windows, floor ledges, pilasters and balconies on all four walls.

    The relief matters to the lidar: real facades are 0.2-1 m deep, not planes, so a
    facade fills two or three grid cells, as in the real scans, rather than one.
    """
    half = (length / 2, depth / 2)
    floors = np.arange(1.0, height - 1.6, 3.0)
    pilasters = rng.random() < 0.5
    balconies = rng.random() < 0.35
    panes, lo_all, hi_all, mat_all = [], [], [], []

    def add(side, u, v, z, mat):
        lo, hi = _wall_boxes(side, half, u, v, z)
        lo_all.append(lo)
        hi_all.append(hi)
        mat_all.append(np.full(len(lo), mat))

    for side in range(4):
        wall_len = length if side < 2 else depth
        (nx, ny), (tx, ty) = _SIDES[side]
        n = max(int((wall_len - 1.5) // 3.2), 0)
        centres = (np.arange(n) - (n - 1) / 2) * 3.2
        c, z0 = (g.ravel() for g in np.meshgrid(centres, floors))
        if len(c):
            # glass panes 1.2 x 1.4 m, 1 cm proud of the wall
            base = np.column_stack(
                [nx * (half[0] + 0.01) + tx * (c - 0.6), ny * (half[1] + 0.01) + ty * (c - 0.6), z0]
            )
            along = np.array([tx * 1.2, ty * 1.2, 0.0])
            up = np.array([0.0, 0.0, 1.4])
            panes.append(np.stack([base, base + along, base + along + up, base + up], axis=1))
        if balconies and side < 2:
            b = (z0 > 3.0) & (rng.random(len(c)) < 0.5)
            u = np.column_stack([c[b] - 1.2, c[b] + 1.2])
            add(
                side,
                u,
                np.tile([0.0, 1.1], (b.sum(), 1)),
                np.column_stack([z0[b] - 1.0, z0[b] - 0.88]),
                _CONCRETE,
            )
            add(
                side,
                u,
                np.tile([1.0, 1.1], (b.sum(), 1)),
                np.column_stack([z0[b] - 0.88, z0[b]]),
                _RAIL,
            )
        ledges = floors[floors > 2.0]
        add(
            side,
            np.tile([-wall_len / 2, wall_len / 2], (len(ledges), 1)),
            np.tile([0.0, 0.15], (len(ledges), 1)),
            np.column_stack([ledges - 0.4, ledges - 0.2]),
            _CONCRETE,
        )
        if pilasters:
            pc = np.arange(-wall_len / 2 + 0.2, wall_len / 2, 4.8)
            add(
                side,
                np.column_stack([pc, pc + 0.4]),
                np.tile([0.0, 0.25], (len(pc), 1)),
                np.tile([0.0, height], (len(pc), 1)),
                _CONCRETE,
            )
    parts = [boxes(np.concatenate(lo_all), np.concatenate(hi_all), np.concatenate(mat_all))]
    if panes:
        p = np.concatenate(panes)
        parts.append(quads(p, np.full(len(p), _GLASS)))
    return TriMesh.concat(parts)


def building(
    length: float, depth: float, height: float, facade: str, rng: np.random.Generator
) -> TriMesh:
    """A block with a flat roof and a relief of windows and ledges; ``length`` along x."""
    body = box((-length / 2, -depth / 2, 0.0), (length / 2, depth / 2, height), facade, "roof")
    return TriMesh.concat([body, _facade(length, depth, height, rng)])


def tree(
    trunk_h: float, trunk_r: float, crown: tuple[float, float, float], rng: np.random.Generator
) -> TriMesh:
    """A hexagonal trunk and a rough crown whose bottom overlaps the trunk top."""
    rz = crown[2]
    trunk = prism(trunk_r, trunk_r, 0.0, trunk_h + 0.3 * rz, 6, "bark")
    return TriMesh.concat([trunk, blob((0.0, 0.0, trunk_h + rz), crown, "foliage", rng)])


def bush(radius: float, height: float, rng: np.random.Generator) -> TriMesh:
    return blob((0.0, 0.0, height / 2), (radius, radius, height / 2), "hedge", rng, roughness=0.3)


def hedge(length: float, width: float, height: float, rng: np.random.Generator) -> TriMesh:
    """A trimmed hedge: a box with its top vertices jittered."""
    m = box((-length / 2, -width / 2, 0.0), (length / 2, width / 2, height), "hedge")
    v = m.vertices.copy()
    v[4:, 2] += rng.uniform(-0.1, 0.1, 4)
    return TriMesh(v, m.faces, m.material)


def fence(length: float, height: float, metal: bool) -> TriMesh:
    """Posts every 2.5 m and two rails: beams pass between them as through a real fence."""
    mat = "fence_metal" if metal else "fence_wood"
    parts = []
    for x in np.arange(-length / 2, length / 2 + 1e-6, 2.5):
        parts.append(box((x - 0.04, -0.04, 0.0), (x + 0.04, 0.04, height), mat))
    for z in (0.3 * height, 0.85 * height):
        parts.append(box((-length / 2, -0.02, z - 0.05), (length / 2, 0.02, z + 0.05), mat))
    return TriMesh.concat(parts)


def wall(length: float, height: float, thickness: float = 0.25) -> TriMesh:
    return box(
        (-length / 2, -thickness / 2, 0.0), (length / 2, thickness / 2, height), "wall_stone"
    )


def pole(height: float, sign: bool) -> TriMesh:
    """A lamp or sign post; a sign plate (retro-reflective) faces the road (local -y)."""
    parts = [prism(0.07, 0.07, 0.0, height, 8, "pole_metal")]
    if sign:
        parts.append(box((-0.35, -0.1, 2.1), (0.35, -0.07, 2.8), "sign_plate"))
    return TriMesh.concat(parts)


def clutter(length: float, width: float, height: float, material: str) -> TriMesh:
    """A bin, a bollard, a parked bike: a box is all the lidar needs of it."""
    return box((-length / 2, -width / 2, 0.0), (length / 2, width / 2, height), material)


def parked_car(length: float, width: float, height: float, paint: str) -> TriMesh:
    """A car standing on z = 0 (static world frame convention)."""
    m = car(length, width, height, paint)
    return TriMesh(m.vertices + [0.0, 0.0, height / 2], m.faces, m.material)
