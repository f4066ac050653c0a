"""Objects along one side of one road, at fixed places of the cross-section.

Facades behind the property line (with front yards, fences, walls, hedges, bushes and a
second row behind), poles and street trees on the sidewalk, clutter at its back, parked
cars bumper to bumper in the parking lane. Each is checked for clearance when proposed;
a building that would touch a road (the inside of a curve, a side street) is tried again
as its two halves, then their halves.
"""

from __future__ import annotations

import numpy as np

from flowcore.sim.materials import CAR_PAINTS
from flowcore.sim.placed import Clearance, Placed, footprint
from flowcore.sim.route import Centreline
from flowcore.sim.style import TownStyle

FACADES = ("plaster", "plaster", "brick", "concrete")
CLUTTER = ("pole_metal", "fence_wood", "concrete", "car_paint_dark", "bike_metal", "hedge")


class RoadsideProposer:
    """Objects along one side of one road, each checked for clearance when proposed."""

    def __init__(
        self,
        road: Centreline,
        index: int,
        side: float,
        style: TownStyle,
        rng: np.random.Generator,
        clearance: Clearance,
    ):
        self.road, self.index, self.side, self.style, self.rng = road, index, side, style, rng
        self.clearance = clearance
        self.out: list[Placed] = []

    def put(
        self,
        kind: str,
        s: float,
        d: float,
        length: float,
        width: float,
        dims,
        material: str,
        zone: str,
    ) -> bool:
        xy, z, heading = self.road.offset(np.array([s]), np.array([self.side * d]))
        yaw = float(heading[0]) + (0.0 if self.side > 0 else np.pi)  # local -y faces the road
        fp = footprint(xy[0], yaw, length, width)
        seed = int(self.rng.integers(2**31))
        if not self.clearance.ok(fp, zone, self.index, s):
            return False
        self.out.append(Placed(kind, xy[0], float(z[0]), yaw, tuple(dims), material, seed, fp))
        return True

    def building(
        self, s: float, length: float, d_front: float, depth: float, height: float, facade: str
    ) -> None:
        """A building from arc length ``s`` on; where it would touch a road (the inside of a
        curve, a side street) its two halves are tried, then their halves."""
        pieces = [(s, length)]
        for _ in range(3):
            rest = []
            for s0, ln in pieces:
                if not self.put(
                    "building",
                    s0 + ln / 2,
                    d_front + depth / 2,
                    ln,
                    depth,
                    (ln, depth, height),
                    facade,
                    "off",
                ):
                    if ln > 8.0:
                        rest += [(s0, ln / 2), (s0 + ln / 2, ln / 2)]
            pieces = rest

    def run(self) -> list[Placed]:
        st, rp, rng = self.style, self.style.road, self.rng
        s0, s1 = float(self.road.s[0]), float(self.road.s[-1])
        # facades and property lines, lot by lot
        s = s0 + rng.uniform(0.0, 10.0)
        while s < s1:
            if rng.random() < st.p_building:
                length = rng.uniform(*st.building_len_m)
                depth = rng.uniform(*st.building_depth_m)
                setback = rng.uniform(*st.building_setback_m)
                front = rp.outer_m + 0.3 + setback
                facade = FACADES[int(rng.integers(len(FACADES)))]
                self.building(s, length, front, depth, rng.uniform(*st.building_height_m), facade)
                self._yard(s, length, setback)
                if rng.random() < st.p_backdrop:
                    # a second row behind the first closes the view through its gaps
                    d2 = rng.uniform(8.0, 16.0)
                    h2 = rng.uniform(*st.building_height_m) * 1.3
                    self.building(s, length, front + depth + 3.0, d2, h2, facade)
            else:
                length = rng.uniform(10.0, 25.0)
                self._yard(s, length, 8.0)
            s += length + rng.uniform(*st.building_gap_m)
        # street furniture and street trees on the sidewalk
        s = s0 + rng.uniform(0.0, 20.0)
        while s < s1:
            self.put(
                "pole",
                s,
                rp.half_width_m + 0.4,
                0.3,
                0.3,
                (rng.uniform(4.0, 8.0), float(rng.random() < 0.3)),
                "pole_metal",
                "walk",
            )
            s += rng.uniform(*st.pole_spacing_m)
        s = s0 + rng.uniform(0.0, 8.0)
        while s < s1:
            if rng.random() < st.p_tree:
                self._tree(s, rp.outer_m - 0.8, "walk")
            s += rng.uniform(*st.tree_spacing_m)
        s = s0 + rng.uniform(0.0, 10.0)
        while s < s1:
            # bins, bollards, parked bikes, boxes: clutter at the back of the sidewalk
            if rng.random() < st.p_clutter:
                ln, wd, ht = rng.uniform(0.3, 1.8), rng.uniform(0.3, 0.8), rng.uniform(0.5, 1.4)
                mat = CLUTTER[int(rng.integers(len(CLUTTER)))]
                self.put("clutter", s, rp.outer_m - wd / 2 - 0.1, ln, wd, (ln, wd, ht), mat, "walk")
            s += rng.uniform(*st.clutter_spacing_m)
        # parked cars, bumper to bumper with gaps, in the parking lane
        if rp.parking_m >= 1.9:
            s = s0 + rng.uniform(0.0, 6.0)
            while s < s1:
                length = rng.uniform(3.8, 4.8)
                if rng.random() < st.p_parked:
                    w, h = rng.uniform(1.65, 1.85), rng.uniform(1.4, 1.6)
                    paint = CAR_PAINTS[int(rng.integers(len(CAR_PAINTS)))]
                    d = rp.half_width_m - rp.parking_m / 2
                    self.put(
                        "parked_car", s + length / 2, d, length, w, (length, w, h), paint, "road"
                    )
                s += (
                    length
                    + rng.uniform(0.8, 3.0)
                    + (rng.uniform(5.0, 30.0) if rng.random() < 0.2 else 0.0)
                )
        return self.out

    def _yard(self, s: float, length: float, setback: float) -> None:
        st, rp, rng = self.style, self.style.road, self.rng
        d_line = rp.outer_m + 0.25  # inner edge of fences, walls and hedges
        u = rng.random()
        kinds = (("fence", st.p_fence), ("wall", st.p_wall), ("hedge", st.p_hedge))
        acc = 0.0
        for kind, p in kinds:
            acc += p
            if u < acc:
                # pieces of <= 8 m follow the road's curvature
                n = max(1, int(np.ceil(length / 8.0)))
                piece = length / n
                for k in range(n):
                    sc = s + (k + 0.5) * piece
                    h = {
                        "fence": 1.2,
                        "wall": rng.uniform(0.6, 1.8),
                        "hedge": rng.uniform(0.8, 1.6),
                    }[kind]
                    if kind == "hedge":
                        self.put(
                            kind, sc, d_line + 0.4, piece, 0.8, (piece, 0.8, h), "hedge", "off"
                        )
                    else:
                        mat = (
                            "fence_metal"
                            if (kind == "fence" and rng.random() < 0.4)
                            else "fence_wood"
                        )
                        self.put(kind, sc, d_line + 0.15, piece, 0.3, (piece, h), mat, "off")
                break
        if setback >= 2.5:
            for _ in range(int(rng.integers(1, 4))):
                sc = s + rng.uniform(0.1, 0.9) * length
                d = rp.outer_m + rng.uniform(1.2, setback - 0.8)
                if rng.random() < 0.5:
                    self._tree(sc, d, "off")
                else:
                    r = rng.uniform(0.5, 1.2)
                    self.put(
                        "bush", sc, d, 2 * r, 2 * r, (r, rng.uniform(0.6, 1.5)), "hedge", "off"
                    )

    def _tree(self, s: float, d: float, zone: str) -> None:
        rng = self.rng
        r_trunk = rng.uniform(0.12, 0.3)
        crown = rng.uniform(1.5, 3.3)
        dims = (rng.uniform(1.8, 3.5), r_trunk, crown, rng.uniform(0.8, 1.2), rng.uniform(1.4, 3.0))
        self.put("tree", s, d, 2 * r_trunk + 0.3, 2 * r_trunk + 0.3, dims, "foliage", zone)
