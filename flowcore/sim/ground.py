"""Road surfaces, lane paint, curbs, sidewalks and terrain, as quads along every road.

Each road is cut into 1.5 m segments. A segment's carriageway is left out where an earlier
road (the main road before side streets, an earlier pass before a revisit) already paves
the place, so surfaces never lie on top of each other; a sidewalk is left out where it
would stand on any carriageway or on an earlier pass's sidewalk (the mouth of a side
street, the inside of a tight turn). Terrain under everything is 3 cm below the nearest
road, so the road, not the terrain, is what a beam meets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flowcore.sim.materials import MATERIAL_ID
from flowcore.sim.meshes import TriMesh
from flowcore.sim.route import Centreline
from flowcore.sim.style import RoadProfile

SEGMENT_M = 1.5
TERRAIN_DROP_M = 0.03
SIDE_ROAD_DROP_M = 0.002  # later roads sit 2 mm lower: no two surfaces tie for a beam
FOLD = 0.9  # a strip whose inner edge would pass the centre of curvature is left out


@dataclass(frozen=True)
class RoadGround:
    """Segments of one road.

    Attributes:
        s: (K,) segment knots, m.
        mid_xy: (K-1, 2) segment midpoints.
        keep_road: (K-1,) bool, carriageway drawn.
        keep_walk: (K-1, 2) bool, sidewalk drawn on the right (0) and left (1).
        dashed: (K-1,) bool, centre line painted in this segment.
    """

    road: Centreline
    index: int
    s: np.ndarray
    mid_xy: np.ndarray
    keep_road: np.ndarray
    keep_walk: np.ndarray
    dashed: np.ndarray


def plan_ground(
    roads: tuple[Centreline, ...], profile: RoadProfile, dash_m: tuple[float, float]
) -> list[RoadGround]:
    """Segments and their keep masks for every road (the main road first)."""
    xy = np.concatenate([r.xy for r in roads])
    rid = np.concatenate([np.full(len(r.s), k) for k, r in enumerate(roads)])
    s_all = np.concatenate([r.s for r in roads])
    tree = cKDTree(xy)
    W, S = profile.half_width_m, profile.sidewalk_m
    out = []
    for k, road in enumerate(roads):
        s = np.arange(road.s[0], road.s[-1], SEGMENT_M)
        s_mid = s[:-1] + SEGMENT_M / 2
        mid, _, heading = road.at(s_mid)
        keep_road = np.ones(len(s_mid), dtype=bool)
        for j, near in enumerate(tree.query_ball_point(mid, W - 0.05)):
            near = np.asarray(near, dtype=np.int64)
            earlier = (rid[near] < k) | ((rid[near] == k) & (s_all[near] < s_mid[j] - 30.0))
            keep_road[j] = not earlier.any()
        keep_walk = np.ones((len(s_mid), 2), dtype=bool)
        normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
        for side in (0, 1):
            centre = mid + (1 if side else -1) * (W + S / 2) * normal
            for j, near in enumerate(tree.query_ball_point(centre, W + S)):
                near = np.asarray(near, dtype=np.int64)
                if not len(near):
                    continue
                dist = np.linalg.norm(xy[near] - centre[j], axis=1)
                same = rid[near] == k
                far = np.abs(s_all[near] - s_mid[j]) > 30.0
                on_road = (dist < W + 0.05) & (~same | far)
                on_walk = same & (s_all[near] < s_mid[j] - 30.0)
                keep_walk[j, side] = not (on_road.any() or on_walk.any())
        dashed = (s_mid % (dash_m[0] + dash_m[1])) < dash_m[0]
        out.append(RoadGround(road, k, s, mid, keep_road, keep_walk, dashed))
    return out


def _quads(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, material: np.ndarray
) -> TriMesh:
    """Quads a-b-c-d (each (n, 3)), two triangles each."""
    n = len(a)
    v = np.stack([a, b, c, d], axis=1).reshape(-1, 3)
    base = 4 * np.arange(n)[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
    return TriMesh(v, faces, np.repeat(np.asarray(material, dtype=np.int16), 2))


def road_mesh(g: RoadGround, profile: RoadProfile, segments: np.ndarray) -> TriMesh:
    """Carriageway, paint, curbs and sidewalks of the given segment indices of one road."""
    if not len(segments):
        return TriMesh.empty()
    W, S = profile.half_width_m, profile.sidewalk_m
    c, e = profile.centre_line_m, profile.edge_line_m
    s0, s1 = g.s[segments], g.s[segments + 1]
    kappa = g.road.curvature_at(0.5 * (s0 + s1))
    z_road = -SIDE_ROAD_DROP_M if g.index > 0 else 0.0
    m = MATERIAL_ID

    def at(s: np.ndarray, d: float, dz: float) -> np.ndarray:
        xy, z, _ = g.road.offset(s, np.full(len(s), d))
        return np.column_stack([xy, z + dz])

    def strip(d0: float, d1: float, dz: float, mat: np.ndarray, keep: np.ndarray) -> TriMesh:
        # the strip's edge nearer the centre of curvature must not pass it
        keep = keep & (kappa * d1 < FOLD) & (kappa * d0 < FOLD)
        if not keep.any():
            return TriMesh.empty()
        k = keep
        return _quads(
            at(s0[k], d1, dz), at(s0[k], d0, dz), at(s1[k], d0, dz), at(s1[k], d1, dz), mat[k]
        )

    def wall(d: float, z0: float, z1: float, mat: int, keep: np.ndarray) -> TriMesh:
        keep = keep & (kappa * d < FOLD)
        if not keep.any():
            return TriMesh.empty()
        k = keep
        return _quads(
            at(s0[k], d, z0),
            at(s1[k], d, z0),
            at(s1[k], d, z1),
            at(s0[k], d, z1),
            np.full(k.sum(), mat),
        )

    road = g.keep_road[segments]
    asphalt = np.full(len(segments), m["asphalt"])
    paint = np.full(len(segments), m["lane_paint"])
    centre = np.where(g.dashed[segments], m["lane_paint"], m["asphalt"])
    parts = [strip(-c / 2, c / 2, z_road, centre, road)]
    for sg in (-1.0, 1.0):
        edges = [c / 2, c / 2 + profile.lane_m, c / 2 + profile.lane_m + e, W]
        mats = [asphalt, paint, asphalt]
        for (d0, d1), mat in zip(zip(edges[:-1], edges[1:], strict=True), mats, strict=True):
            lo, hi = sorted((sg * d0, sg * d1))
            parts.append(strip(lo, hi, z_road, mat, road))
        walk = g.keep_walk[segments, int(sg > 0)]
        lo, hi = sorted((sg * W, sg * (W + S)))
        parts.append(strip(lo, hi, profile.curb_m, np.full(len(segments), m["sidewalk"]), walk))
        parts.append(wall(sg * W, 0.0, profile.curb_m, m["curb"], walk))
        parts.append(wall(sg * (W + S), -TERRAIN_DROP_M, profile.curb_m, m["curb"], walk))
    return TriMesh.concat(parts)


def terrain_mesh(lo_xy: np.ndarray, size_m: float, z_of: callable, step_m: float = 8.0) -> TriMesh:
    """A coarse height field over one tile, ``z_of((N, 2)) -> (N,)`` giving its height."""
    n = int(round(size_m / step_m)) + 1
    g = np.linspace(0.0, size_m, n)
    X, Y = np.meshgrid(lo_xy[0] + g, lo_xy[1] + g, indexing="ij")
    xy = np.column_stack([X.ravel(), Y.ravel()])
    v = np.column_stack([xy, z_of(xy)])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    faces = np.concatenate([np.stack([a, a + n, a + n + 1], 1), np.stack([a, a + n + 1, a + 1], 1)])
    return TriMesh(v, faces, np.full(len(faces), MATERIAL_ID["terrain"], dtype=np.int16))
