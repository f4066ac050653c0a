"""The meshes of the agents, in their box frame (box centre at the origin, x forward, z up).

Each fits ``BOX_MARGIN_M`` inside its box ``l x w x h``, so that the labelled box contains
every point the lidar sees of it, range noise included.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from flowcore.sim.materials import MATERIAL_ID
from flowcore.sim.meshes import TriMesh, box, frustum, prism, quad_strip

_PLATE = MATERIAL_ID["licence_plate"]


def car(length: float, width: float, height: float, paint: str) -> TriMesh:
    """Body, glass cabin, tyres and plates inside the box centred at the origin."""
    z0 = -height / 2
    clearance, belt = 0.28, 0.6 * height
    hl, hw = length / 2, width / 2
    body = box((-hl, -hw, z0 + clearance), (hl, hw, z0 + belt), paint)
    cabin = frustum(
        (-0.40 * length, -0.46 * width, z0 + belt),
        (0.22 * length, 0.46 * width, height / 2),
        (-0.33 * length, 0.08 * length),
        (-0.40 * width, 0.40 * width),
        "car_glass",
        paint,
    )
    parts = [body, cabin]
    for wx in (-0.32 * length, 0.32 * length):
        for wy in (-hw + 0.02, hw - 0.22):
            parts.append(
                box((wx - 0.32, wy, z0), (wx + 0.32, wy + 0.2, z0 + clearance + 0.15), "tyre")
            )
    for sx in (-1.0, 1.0):
        x = sx * (hl + 0.005)
        lo = np.array([[x, -0.26, z0 + 0.35], [x, 0.26, z0 + 0.35]])
        parts.append(quad_strip(lo, lo + [0.0, 0.0, 0.11], np.array([_PLATE])))
    return TriMesh.concat(parts)


def van(length: float, width: float, height: float, paint: str) -> TriMesh:
    """A tall box body with a short sloped front."""
    z0 = -height / 2
    hl, hw = length / 2, width / 2
    body = frustum(
        (-hl, -hw, z0 + 0.3), (hl, hw, height / 2), (-hl, hl - 0.9), (-hw, hw), paint, paint
    )
    glass = box(
        (hl - 0.75, -0.9 * hw, z0 + 0.55 * height),
        (hl - 0.45, 0.9 * hw, z0 + 0.85 * height),
        "car_glass",
    )
    parts = [body, glass]
    for wx in (-0.3 * length, 0.3 * length):
        for wy in (-hw + 0.02, hw - 0.24):
            parts.append(box((wx - 0.35, wy, z0), (wx + 0.35, wy + 0.22, z0 + 0.6), "tyre"))
    return TriMesh.concat(parts)


def pedestrian(length: float, width: float, height: float) -> TriMesh:
    """Legs, torso and head as prisms, inside the box centred at the origin."""
    z0 = -height / 2
    rx, ry = 0.35 * length, 0.4 * width
    legs = prism(0.6 * rx, 0.8 * ry, z0, z0 + 0.48 * height, 8, "clothing")
    torso = prism(rx, ry, z0 + 0.48 * height, z0 + 0.83 * height, 8, "clothing")
    head = prism(0.09, 0.08, z0 + 0.83 * height, height / 2, 6, "skin")
    return TriMesh.concat([legs, torso, head])


def cyclist(length: float, width: float, height: float) -> TriMesh:
    """Two wheels, a frame and a rider, inside the box centred at the origin."""
    z0 = -height / 2
    hl = length / 2
    r = min(0.34, 0.2 * length)
    parts = []
    for wx in (-hl + r, hl - r):
        parts.append(box((wx - r, -0.025, z0), (wx + r, 0.025, z0 + 2 * r), "tyre"))
    parts.append(box((-hl + r, -0.03, z0 + r), (hl - r, 0.03, z0 + 2.4 * r), "bike_metal"))
    rider = prism(
        0.18, 0.4 * width, z0 + 2.2 * r, z0 + 0.88 * height, 8, "clothing", cx=-0.1 * length
    )
    head = prism(0.1, 0.09, z0 + 0.88 * height, height / 2, 6, "skin", cx=-0.05 * length)
    return TriMesh.concat([*parts, rider, head])


BOX_MARGIN_M = 0.07  # agents' meshes keep this far inside their box: 3 sigma of range noise

_VEHICLES = frozenset({"Car", "Van", "Truck", "Tram", "Misc"})
_PEOPLE = frozenset({"Pedestrian", "Person", "Person_sitting"})


@lru_cache(maxsize=4096)
def agent_mesh(cls: str, length: float, width: float, height: float, paint: str) -> TriMesh:
    """An agent's mesh in its box frame, at least ``BOX_MARGIN_M`` inside the box.

    The margin keeps every return, range noise included (it is clipped at 3 sigma), inside
    the labelled box, as a box label in KITTI encloses all of its object's points.
    """
    m = 2 * BOX_MARGIN_M
    ln, wd, ht = length - m, width - m, height - m
    if cls in _PEOPLE:
        mesh = pedestrian(ln, wd, ht)
    elif cls == "Cyclist":
        mesh = cyclist(ln, wd, ht)
    elif cls == "Car":
        mesh = car(ln, wd, ht, paint)
    elif cls in _VEHICLES:
        mesh = van(ln, wd, ht, paint)
    else:
        raise ValueError(f"no mesh for agent class {cls!r}")
    return mesh
