"""Triangle meshes with a material per face, and the cheap primitives the town is made of.

Meshes are plain arrays (no trimesh objects) so that tiles and agents concatenate and
transform with numpy; trimesh supplies only the icosphere the tree crowns start from.
Faces wind counter-clockwise seen from outside.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flowcore.sim.materials import MATERIAL_ID


@dataclass(frozen=True)
class TriMesh:
    """Attributes: vertices (V, 3) float64, faces (F, 3) int64, material (F,) int16 ids."""

    vertices: np.ndarray
    faces: np.ndarray
    material: np.ndarray

    @staticmethod
    def empty() -> TriMesh:
        return TriMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int16))

    @staticmethod
    def concat(parts: list[TriMesh]) -> TriMesh:
        parts = [p for p in parts if len(p.faces)]
        if not parts:
            return TriMesh.empty()
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        return TriMesh(
            np.concatenate([p.vertices for p in parts]),
            np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)]),
            np.concatenate([p.material for p in parts]),
        )

    def transformed(self, T: np.ndarray) -> TriMesh:
        """The mesh moved by a 4x4 rigid transform."""
        return TriMesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.faces, self.material)


def _mat(name: str, n: int) -> np.ndarray:
    return np.full(n, MATERIAL_ID[name], dtype=np.int16)


def quad_strip(left: np.ndarray, right: np.ndarray, material: np.ndarray) -> TriMesh:
    """Quads between two polylines (N, 3): quad k spans samples k, k+1 with ``material[k]``.

    Seen from above (or from the side the left-to-right normal points to), the winding is
    counter-clockwise when ``left`` lies to the left of the direction of travel.
    """
    n = len(left)
    v = np.concatenate([left, right])
    k = np.arange(n - 1)
    tri_a = np.stack([k, n + k, n + k + 1], axis=1)
    tri_b = np.stack([k, n + k + 1, k + 1], axis=1)
    faces = np.stack([tri_a, tri_b], axis=1).reshape(-1, 3)
    return TriMesh(v, faces, np.repeat(np.asarray(material, dtype=np.int16), 2))


_BOX_FACES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # bottom (z-)
        [4, 5, 6], [4, 6, 7],  # top (z+)
        [0, 1, 5], [0, 5, 4],  # y-
        [2, 3, 7], [2, 7, 6],  # y+
        [1, 2, 6], [1, 6, 5],  # x+
        [3, 0, 4], [3, 4, 7],  # x-
    ]
)  # fmt: skip


def box(
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    side: str,
    top: str | None = None,
) -> TriMesh:
    """Axis-aligned box from corner ``lo`` to ``hi``; sides and bottom ``side``, top ``top``."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ],
        dtype=np.float64,
    )
    mat = _mat(side, 12)
    mat[2:4] = MATERIAL_ID[top or side]
    return TriMesh(v, _BOX_FACES.copy(), mat)


def boxes(lo: np.ndarray, hi: np.ndarray, material: np.ndarray) -> TriMesh:
    """Many axis-aligned boxes at once: corners (B, 3) ``lo`` and ``hi``, ``material`` (B,) ids."""
    lo, hi = (
        np.asarray(lo, dtype=np.float64).reshape(-1, 3),
        np.asarray(hi, dtype=np.float64).reshape(-1, 3),
    )
    pick = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]
    )
    v = np.where(pick[None].astype(bool), hi[:, None, :], lo[:, None, :]).reshape(-1, 3)
    faces = (_BOX_FACES[None] + 8 * np.arange(len(lo))[:, None, None]).reshape(-1, 3)
    return TriMesh(v, faces, np.repeat(np.asarray(material, dtype=np.int16), 12))


def quads(corners: np.ndarray, material: np.ndarray) -> TriMesh:
    """Many quads at once: (Q, 4, 3) corners in order around each, ``material`` (Q,) ids."""
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 3)
    base = 4 * np.arange(len(c))[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
    return TriMesh(c.reshape(-1, 3), faces, np.repeat(np.asarray(material, dtype=np.int16), 2))


def frustum(
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    top_x: tuple[float, float],
    top_y: tuple[float, float],
    side: str,
    top: str,
) -> TriMesh:
    """A box whose top face is shrunk to ``top_x`` x ``top_y`` (a car cabin, a roof)."""
    m = box(lo, hi, side, top)
    v = m.vertices.copy()
    v[4:, 0] = [top_x[0], top_x[1], top_x[1], top_x[0]]
    v[4:, 1] = [top_y[0], top_y[0], top_y[1], top_y[1]]
    return TriMesh(v, m.faces, m.material)


def prism(
    rx: float,
    ry: float,
    z0: float,
    z1: float,
    n: int,
    side: str,
    *,
    cx: float = 0.0,
    cy: float = 0.0,
) -> TriMesh:
    """Upright elliptic prism with ``n`` sides and a top cap (trunks, poles, legs)."""
    a = np.arange(n) * 2 * np.pi / n
    ring = np.stack([cx + rx * np.cos(a), cy + ry * np.sin(a)], axis=1)
    v = np.concatenate(
        [
            np.column_stack([ring, np.full(n, z0)]),
            np.column_stack([ring, np.full(n, z1)]),
            [[cx, cy, z1]],
        ]
    )
    k = np.arange(n)
    k1 = (k + 1) % n
    sides = np.concatenate([np.stack([k, k1, n + k1], 1), np.stack([k, n + k1, n + k], 1)])
    cap = np.stack([n + k, n + k1, np.full(n, 2 * n)], 1)
    return TriMesh(v, np.concatenate([sides, cap]), _mat(side, len(sides) + n))


@lru_cache(maxsize=1)
def _unit_sphere() -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=1)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def blob(
    centre: tuple[float, float, float],
    radii: tuple[float, float, float],
    material: str,
    rng: np.random.Generator,
    *,
    roughness: float = 0.25,
) -> TriMesh:
    """A rough ellipsoid of 80 faces: a tree crown or a bush, vertices pushed in and out."""
    v, f = _unit_sphere()
    bump = 1.0 + roughness * rng.uniform(-1.0, 1.0, len(v))
    return TriMesh(
        v * bump[:, None] * np.asarray(radii) + np.asarray(centre), f.copy(), _mat(material, len(f))
    )
