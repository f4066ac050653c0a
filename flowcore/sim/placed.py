"""A static object of the town as a small record, its footprint, and the clearance rule.

An object must keep clear of every carriageway (and, unless it belongs on the sidewalk,
every sidewalk) of the whole road network; a parked car may stand in the parking lane of
its own road only. The mesh of an object is made from its record when a tile needs it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flowcore.sim import shapes
from flowcore.sim.meshes import TriMesh
from flowcore.sim.route import Centreline
from flowcore.sim.style import TownStyle


@dataclass(frozen=True)
class Placed:
    """One static object.

    Attributes:
        kind: "building", "tree", "bush", "hedge", "fence", "wall", "pole", "clutter" or
            "parked_car".
        xy: (2,) map position of the object's origin (footprint centre), m.
        z: ground height there, m.
        yaw: heading of the object's local x axis, rad.
        dims: kind-specific sizes (see :meth:`mesh`).
        material: facade or paint name where the kind has a choice.
        seed: seed of the object's own random shape details.
        footprint: (4, 2) corners of the ground footprint in the map frame.
    """

    kind: str
    xy: np.ndarray
    z: float
    yaw: float
    dims: tuple[float, ...]
    material: str
    seed: int
    footprint: np.ndarray

    def mesh(self) -> TriMesh:
        """The object's mesh in the map frame."""
        rng = np.random.default_rng(self.seed)
        d = self.dims
        local = {
            "building": lambda: shapes.building(d[0], d[1], d[2], self.material, rng),
            "tree": lambda: shapes.tree(d[0], d[1], (d[2], d[2] * d[3], d[4]), rng),
            "bush": lambda: shapes.bush(d[0], d[1], rng),
            "hedge": lambda: shapes.hedge(d[0], d[1], d[2], rng),
            "fence": lambda: shapes.fence(d[0], d[1], metal=self.material == "fence_metal"),
            "wall": lambda: shapes.wall(d[0], d[1]),
            "pole": lambda: shapes.pole(d[0], sign=d[1] > 0),
            "parked_car": lambda: shapes.parked_car(d[0], d[1], d[2], self.material),
            "clutter": lambda: shapes.clutter(d[0], d[1], d[2], self.material),
        }[self.kind]()
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        T = np.array(
            [[c, -s, 0, self.xy[0]], [s, c, 0, self.xy[1]], [0, 0, 1, self.z], [0, 0, 0, 1.0]]
        )
        return local.transformed(T)


def footprint(xy: np.ndarray, yaw: float, length: float, width: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    ax, ay = np.array([c, s]) * length / 2, np.array([-s, c]) * width / 2
    return np.stack([xy - ax - ay, xy + ax - ay, xy + ax + ay, xy - ax + ay])


class Clearance:
    """Whether a footprint keeps clear of the road network (see the module docstring)."""

    def __init__(self, roads: tuple[Centreline, ...], style: TownStyle):
        self.rp = style.road
        self.tree = cKDTree(np.concatenate([r.xy for r in roads]))
        self.road_id = np.concatenate([np.full(len(r.s), k) for k, r in enumerate(roads)])
        self.s_all = np.concatenate([r.s for r in roads])

    def ok(self, footprint: np.ndarray, zone: str, road: int, s: float) -> bool:
        pts = np.concatenate([footprint, footprint.mean(axis=0, keepdims=True)])
        if zone == "road":
            # a parked car may stand on its own road only: no sample of another road or of a
            # far part of its own within a carriageway and sidewalk
            near = self.tree.query_ball_point(pts, self.rp.outer_m)
            idx = np.unique(np.concatenate([np.asarray(n, dtype=np.int64) for n in near]))
            return not np.any((self.road_id[idx] != road) | (np.abs(self.s_all[idx] - s) > 15.0))
        clear = self.rp.half_width_m + 0.2 if zone == "walk" else self.rp.outer_m + 0.2
        return bool(np.all(self.tree.query(pts)[0] > clear))
