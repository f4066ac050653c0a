"""The twin's static world, tiled: geometry and materials in one place for lidar and camera.

The town (``TownPlan`` roads, ``layout`` objects, ``ground`` surfaces) is cut into square
tiles of ``TILE_M`` in the map frame. A tile's mesh is built the first time a frame needs
it and kept in a small LRU cache, so a 1.5 km route never holds more than the
neighbourhood of the ego. :meth:`World.scene_near` returns the ray-casting scene of the
tiles within reach of a sensor position; it is cached by its tile set, so consecutive
frames share it and it is rebuilt only when the ego crosses into new tiles. Which tiles
a frame sees depends only on the frame's position, so a frame renders identically alone
or in sequence.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np
from scipy.spatial import cKDTree

from flowcore.sim.ground import TERRAIN_DROP_M, RoadGround, plan_ground, road_mesh, terrain_mesh
from flowcore.sim.meshes import TriMesh
from flowcore.sim.placed import Placed
from flowcore.sim.plan import TownPlan
from flowcore.sim.raycast import RayScene

TILE_M = 64.0
REACH_M = 150.0  # tiles within this distance of the sensor: 120 m range plus object size
SNAP_M = 32.0  # the tile set is chosen for the centre of the sensor's 32 m cell


class _LRU:
    def __init__(self, size: int):
        self.size, self.items, self.lock = size, OrderedDict(), threading.Lock()

    def get(self, key: Hashable, make: Callable[[], object]):
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
        value = make()
        with self.lock:
            self.items[key] = value
            while len(self.items) > self.size:
                self.items.popitem(last=False)
        return value


def tile_of(xy: np.ndarray) -> np.ndarray:
    """(N, 2) map positions -> (N, 2) int64 tile indices."""
    return np.floor(np.asarray(xy) / TILE_M).astype(np.int64)


class World:
    """Static geometry of one town.

    Args:
        plan: roads of the town.
        objects: static objects from :func:`flowcore.sim.layout.lay_out`.
    """

    def __init__(self, plan: TownPlan, objects: list[Placed]):
        self.plan = plan
        self.objects = objects
        dash = (6.0, 12.0) if plan.style.name == "highway" else (3.0, 6.0)
        self.ground: list[RoadGround] = plan_ground(plan.roads, plan.style.road, dash)
        self._objects_by_tile: dict[tuple[int, int], list[int]] = {}
        for i, key in enumerate(
            map(tuple, tile_of(np.array([o.xy for o in objects]).reshape(-1, 2)))
        ):
            self._objects_by_tile.setdefault(key, []).append(i)
        self._segments_by_tile: dict[tuple[int, int], list[tuple[int, np.ndarray]]] = {}
        for g in self.ground:
            keys = tile_of(g.mid_xy)
            uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
            for u, key in enumerate(map(tuple, uniq)):
                self._segments_by_tile.setdefault(key, []).append(
                    (g.index, np.flatnonzero(inverse.ravel() == u))
                )
        xy = np.concatenate([r.xy for r in plan.roads])
        self._road_z = np.concatenate([r.z for r in plan.roads])
        self._road_tree = cKDTree(xy)
        self._tiles = _LRU(256)
        self._keys_of_cell: dict[tuple[int, int], tuple[tuple[int, int], ...]] = {}
        self._scenes = _LRU(3)

    def ground_z(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) road surface height of the nearest road sample."""
        return self._road_z[self._road_tree.query(np.asarray(xy).reshape(-1, 2))[1]]

    def tile_mesh(self, key: tuple[int, int]) -> TriMesh:
        """Everything owned by tile ``key`` (objects by centre, road segments by midpoint)."""
        return self._tiles.get(key, lambda: self._build_tile(key))

    def _build_tile(self, key: tuple[int, int]) -> TriMesh:
        parts = [self.objects[i].mesh() for i in self._objects_by_tile.get(key, [])]
        for road_index, segs in self._segments_by_tile.get(key, []):
            parts.append(road_mesh(self.ground[road_index], self.plan.style.road, segs))
        lo = np.array(key, dtype=np.float64) * TILE_M
        parts.append(terrain_mesh(lo, TILE_M, lambda p: self.ground_z(p) - TERRAIN_DROP_M))
        return TriMesh.concat(parts)

    def tiles_near(self, xy: np.ndarray, reach_m: float = REACH_M) -> tuple[tuple[int, int], ...]:
        """Sorted keys of the tiles whose square comes within ``reach_m`` of ``xy``."""
        lo, hi = tile_of(np.asarray(xy) - reach_m), tile_of(np.asarray(xy) + reach_m)
        keys = []
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                nearest = np.clip(
                    xy, [i * TILE_M, j * TILE_M], [(i + 1) * TILE_M, (j + 1) * TILE_M]
                )
                if np.hypot(*(nearest - xy)) <= reach_m:
                    keys.append((i, j))
        return tuple(keys)

    def warm(self, positions: np.ndarray, *, max_tiles: int = 128) -> None:
        """Build the tile meshes the scenes at ``positions`` (K, >=2) map xy will need.

        Meshes are numpy arrays: a process that warms them before forking workers hands
        them over for free (Embree scenes, in contrast, are built by each worker).
        """
        keys: dict[tuple[int, int], None] = {}
        for xy in np.asarray(positions, dtype=np.float64)[:, :2]:
            cell = tuple(np.floor(xy / SNAP_M).astype(np.int64).tolist())
            keys.update(dict.fromkeys(self._cell_keys(cell)))
        for key in list(keys)[:max_tiles]:
            self.tile_mesh(key)

    def _cell_keys(self, cell: tuple[int, int]) -> tuple[tuple[int, int], ...]:
        keys = self._keys_of_cell.get(cell)
        if keys is None:
            snapped = (np.array(cell, dtype=np.float64) + 0.5) * SNAP_M
            keys = self._keys_of_cell.setdefault(
                cell, self.tiles_near(snapped, REACH_M + SNAP_M / np.sqrt(2.0))
            )
        return keys

    def scene_near(self, xy: np.ndarray) -> RayScene:
        """The ray-casting scene of every tile within reach of map position ``xy``.

        The set is that of the centre of ``xy``'s ``SNAP_M`` cell with the reach grown by
        the cell's half diagonal: it covers ``REACH_M`` around ``xy`` and stays the same
        while the ego crosses the cell (a new BVH every 30-60 frames, not every few).
        """
        cell = tuple(
            np.floor(np.asarray(xy, dtype=np.float64)[:2] / SNAP_M).astype(np.int64).tolist()
        )
        keys = self._keys_of_cell.get(cell)
        if keys is None:
            snapped = (np.array(cell, dtype=np.float64) + 0.5) * SNAP_M
            keys = self._keys_of_cell.setdefault(
                cell, self.tiles_near(snapped, REACH_M + SNAP_M / np.sqrt(2.0))
            )
        return self._scenes.get(keys, lambda: self._build_scene(keys))

    def _build_scene(self, keys: tuple[tuple[int, int], ...]) -> RayScene:
        mesh = TriMesh.concat([self.tile_mesh(k) for k in keys])
        origin = np.array([min(k[0] for k in keys) * TILE_M, min(k[1] for k in keys) * TILE_M, 0.0])
        return RayScene(mesh, origin)
