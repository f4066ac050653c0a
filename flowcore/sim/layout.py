"""Where the static objects stand: buildings, fences, walls, hedges, trees, poles, parked cars.

Objects are proposed along both sides of every road at fixed places of the cross-section
(parked cars in the parking lane, poles and street trees on the sidewalk, fences at the
property line, facades behind it), then filtered: an object must keep clear of every
carriageway (and, unless it belongs on the sidewalk, every sidewalk) of the whole road
network, which removes what a tight turn, a side street or a revisited stretch would put
on a road; and where two objects overlap, the one proposed first stays. The result is a
list of small records; meshes are made from them per tile, on demand.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from shapely import STRtree, polygons

from flowcore.sim.placed import Clearance, Placed, footprint
from flowcore.sim.plan import TownPlan
from flowcore.sim.roadside import FACADES, RoadsideProposer

FILL_STEP_M = 14.0
FILL_REACH_M = 50.0


def lay_out(
    plan: TownPlan, rng: np.random.Generator, *, reserved: list[np.ndarray] = ()
) -> list[Placed]:
    """Every static object of the town, conflicts removed.

    Args:
        reserved: (4, 2) footprints nothing may overlap (recorded agents of a replay).
    """
    roads = plan.roads
    clearance = Clearance(roads, plan.style)
    keep: list[Placed] = []
    for k, road in enumerate(roads):
        for side in (-1.0, 1.0):
            sub = np.random.default_rng([int(rng.integers(2**31)), k, int(side > 0)])
            keep += RoadsideProposer(road, k, side, plan.style, sub, clearance).run()
    fill_rng = np.random.default_rng([int(rng.integers(2**31)), 99])
    keep += [
        p
        for p, zone, s, k in _fill(plan, clearance.tree, clearance.s_all, fill_rng)
        if clearance.ok(p.footprint, zone, k, s)
    ]
    return _resolve_overlaps(keep, list(reserved))


def _fill(plan: TownPlan, tree: cKDTree, s_all: np.ndarray, rng: np.random.Generator) -> list:
    """Blocks behind the road-side rows, on a jittered grid up to ``FILL_REACH_M`` from a road.

    Inner corners of turns and the land between side streets would otherwise stay empty,
    and beams would leave the town through them where real streets end at more houses.
    """
    st = plan.style
    xy = tree.data
    lo, hi = xy.min(axis=0) - FILL_REACH_M, xy.max(axis=0) + FILL_REACH_M
    gx, gy = np.meshgrid(
        np.arange(lo[0], hi[0], FILL_STEP_M), np.arange(lo[1], hi[1], FILL_STEP_M), indexing="ij"
    )
    cand = np.column_stack([gx.ravel(), gy.ravel()])
    dist, idx = tree.query(cand, distance_upper_bound=FILL_REACH_M)
    ok = np.isfinite(dist) & (dist > st.road.outer_m + 6.0)
    cand, idx = cand[ok], idx[ok]
    roads = plan.roads
    road_len = np.cumsum([len(r.s) for r in roads])
    out = []
    for c, i in zip(cand, idx, strict=True):
        c = c + rng.uniform(-0.3, 0.3, 2) * FILL_STEP_M
        k = int(np.searchsorted(road_len, i, side="right"))
        road = roads[k]
        j = i - (road_len[k - 1] if k else 0)
        yaw, z = float(road.heading[j]), float(road.z[j])
        u = rng.random()
        if u < st.p_fill_building:
            ln, wd = rng.uniform(8.0, 13.0), rng.uniform(8.0, 13.0)
            h = rng.uniform(*st.building_height_m)
            facade = FACADES[int(rng.integers(len(FACADES)))]
            fp = footprint(c, yaw, ln, wd)
            out.append(
                (
                    Placed(
                        "building", c, z, yaw, (ln, wd, h), facade, int(rng.integers(2**31)), fp
                    ),
                    "off",
                    float(s_all[i]),
                    k,
                )
            )
        elif u < st.p_fill_building + st.p_fill_tree:
            r_trunk = rng.uniform(0.15, 0.35)
            dims = (
                rng.uniform(2.0, 4.0),
                r_trunk,
                rng.uniform(2.0, 4.0),
                rng.uniform(0.8, 1.2),
                rng.uniform(2.0, 4.0),
            )
            fp = footprint(c, yaw, 2 * r_trunk + 0.3, 2 * r_trunk + 0.3)
            out.append(
                (
                    Placed("tree", c, z, yaw, dims, "foliage", int(rng.integers(2**31)), fp),
                    "off",
                    float(s_all[i]),
                    k,
                )
            )
    return out


def _resolve_overlaps(objs: list[Placed], reserved: list[np.ndarray]) -> list[Placed]:
    """Drop every object overlapping an earlier one or a reserved footprint."""
    fps = [np.asarray(r) for r in reserved] + [o.footprint for o in objs]
    if not fps:
        return []
    polys = polygons(np.stack(fps))
    a, b = STRtree(polys).query(polys, predicate="intersects")
    n_res = len(reserved)
    alive = np.ones(len(fps), dtype=bool)
    earlier: dict[int, list[int]] = {}
    for i, j in zip(a.tolist(), b.tolist(), strict=True):
        if j < i:
            earlier.setdefault(i, []).append(j)
    for i in range(n_res, len(fps)):
        if any(alive[j] for j in earlier.get(i, ())):
            alive[i] = False
    return [o for o, ok in zip(objs, alive[n_res:], strict=True) if ok]
