"""The static town: materials, roads kept clear, ground at the lidar height, lazy tiles."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from flowcore.conventions import LIDAR_HEIGHT_M
from flowcore.sim.lidar import body_range, ray_directions
from flowcore.sim.materials import MATERIAL_ID, MATERIALS, texture_value
from flowcore.sim.world import TILE_M


def test_reflectances_are_kitti_like():
    refl = {m.name: m.reflectance for m in MATERIALS}
    assert all(0.0 <= r <= 1.0 for r in refl.values())
    assert 0.1 <= refl["asphalt"] <= 0.3
    assert refl["lane_paint"] > 0.5 and refl["licence_plate"] > 0.7 and refl["sign_plate"] > 0.9
    assert 0.2 <= refl["foliage"] <= 0.5 and 0.2 <= refl["hedge"] <= 0.5
    assert len(MATERIAL_ID) == len(MATERIALS)


def test_texture_is_fixed_to_the_world():
    rng = np.random.default_rng(0)
    p = rng.uniform(-500, 500, (1000, 3))
    mat = rng.integers(0, len(MATERIALS), 1000)
    a, b = texture_value(mat, p), texture_value(mat, p.copy())
    assert np.array_equal(a, b) and a.min() >= -1.0 and a.max() <= 1.0 and a.std() > 0.3


def test_no_static_object_stands_on_a_carriageway(twin09):
    world = twin09.world
    W = world.plan.style.road.half_width_m
    roads = world.plan.roads
    tree = cKDTree(np.concatenate([r.xy for r in roads]))
    kinds = {o.kind for o in world.objects}
    assert {"building", "tree", "pole", "fence", "parked_car", "wall", "hedge"} <= kinds
    for o in world.objects:
        dist, _ = tree.query(np.concatenate([o.footprint, o.footprint.mean(0, keepdims=True)]))
        if o.kind == "parked_car":  # in the parking lane of its own road only
            assert dist.min() > W - world.plan.style.road.parking_m - 0.3
        else:
            assert dist.min() > W, (o.kind, o.xy)


def test_the_road_is_the_plane_lidar_height_below_the_sensor(twin09):
    T = twin09.T_map_from_lidar[0]
    scene = twin09.world.scene_near(T[:3, 3])
    down = np.array([[0.3, 0.05, -1.0]]) / np.linalg.norm([0.3, 0.05, -1.0])
    face, r, _ = scene.cast(T[:3, 3], down @ T[:3, :3].T, np.array([50.0]))
    assert face[0] >= 0 and scene.material[face[0]] in (
        MATERIAL_ID["asphalt"],
        MATERIAL_ID["lane_paint"],
    )
    assert abs(r[0] * down[0, 2] + LIDAR_HEIGHT_M) < 1e-4


def test_only_tiles_near_the_ego_are_built(twin09):
    twin09.render(0)
    world = twin09.world
    built = list(world._tiles.items)
    xy = twin09.T_map_from_lidar[0, :2, 3]
    for key in built:
        centre = (np.array(key) + 0.5) * TILE_M
        if np.hypot(*(centre - xy)) < 300:
            continue
        # tiles built for other frames (other tests) lie near some ego position
        d = np.hypot(*(twin09.T_map_from_lidar[:, :2, 3] - centre).T).min()
        assert d < 300, key
    total = len(world._objects_by_tile.keys() | world._segments_by_tile.keys())
    assert len(built) < total


def test_the_ego_body_shadows_the_lowest_beams(twin09):
    d, ring = ray_directions(twin09.lidar)
    shadow = np.isfinite(body_range(twin09.lidar))
    assert 0.02 < shadow.mean() < 0.08  # real scans lose about 4 %
    assert ring[shadow].min() >= 40  # only the lower block
    assert len(d) == 128_000 and ring.max() == 63
