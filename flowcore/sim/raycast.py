"""Nearest-hit ray casting against a triangle mesh with Embree (through embreex).

trimesh's ``ray.ray_pyembree`` wraps the same Embree scene; it is used here directly to
skip trimesh's per-call conversions, which cost as much as the casting at 128k rays.
Vertices are stored relative to a local origin in float32: map coordinates of a 5 km
route would lose millimetres in float32, local ones keep micrometres.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from flowcore.sim.meshes import TriMesh

# Embree traversal is thread-safe and embreex releases the GIL while it runs, so a scan's
# rays are cast in chunks on a small pool (the results do not depend on the split).
_WORKERS = 1
_POOL: ThreadPoolExecutor | None = None
_CHUNK_MIN = 16384
_EMBREE_STARTED = False  # Embree's thread pool does not survive fork: see flowcore.sim.parallel


def embree_started() -> bool:
    """Whether this process has built an Embree scene (and started Embree's threads)."""
    return _EMBREE_STARTED


def set_threads(n: int) -> None:
    """Cast on ``n`` threads (1: in the calling thread; worker processes use 1)."""
    global _WORKERS, _POOL
    if _POOL is not None:
        _POOL.shutdown(wait=False)
    _WORKERS = max(1, int(n))
    _POOL = None if _WORKERS == 1 else ThreadPoolExecutor(_WORKERS, thread_name_prefix="raycast")


set_threads(min(4, os.cpu_count() or 1))


class RayScene:
    """An immutable Embree scene of one mesh.

    Attributes:
        origin: (3,) map position of the local frame the vertices are stored in.
        material: (F,) int16 material id of every face.
        n_faces: number of triangles.
    """

    def __init__(self, mesh: TriMesh, origin: np.ndarray):
        self.origin = np.asarray(origin, dtype=np.float64)
        self.material = mesh.material
        self.n_faces = len(mesh.faces)
        self._scene = None
        if self.n_faces:
            global _EMBREE_STARTED
            _EMBREE_STARTED = True
            self._scene = rtcore_scene.EmbreeScene()
            TriangleMesh(
                scene=self._scene,
                vertices=np.ascontiguousarray(mesh.vertices - self.origin, dtype=np.float32),
                indices=np.ascontiguousarray(mesh.faces, dtype=np.int32),
            )

    def cast(
        self, origin_map: np.ndarray, directions: np.ndarray, max_range: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of rays from one point.

        Args:
            origin_map: (3,) ray origin in the map frame.
            directions: (N, 3) unit directions in the map frame.
            max_range: (N,) farthest accepted hit per ray, m.

        Returns:
            face (N,) int32 (-1 for no hit), range (N,) float32 (``max_range`` where no hit),
            normal (N, 3) float32 unnormalised geometric normal of the face hit.
        """
        n = len(directions)
        rng = np.ascontiguousarray(max_range, dtype=np.float32)
        if self._scene is None or n == 0:
            return np.full(n, -1, dtype=np.int32), rng.copy(), np.zeros((n, 3), np.float32)
        o = np.ascontiguousarray(
            np.broadcast_to((origin_map - self.origin).astype(np.float32), (n, 3))
        )
        d = np.ascontiguousarray(directions, dtype=np.float32)
        if _POOL is None or n < 2 * _CHUNK_MIN:
            parts = [self._run(o, d, rng)]
        else:
            cuts = np.linspace(0, n, _WORKERS + 1).astype(int)
            jobs = [
                _POOL.submit(self._run, o[a:b], d[a:b], rng[a:b])
                for a, b in zip(cuts[:-1], cuts[1:], strict=True)
            ]
            parts = [j.result() for j in jobs]
        if len(parts) == 1:
            return parts[0]
        face, t, normal = (np.concatenate(x) for x in zip(*parts, strict=True))
        return face, t, normal

    def _run(self, o: np.ndarray, d: np.ndarray, max_range: np.ndarray):
        # a miss keeps its primID -1 and its tfar at the given maximum
        res = self._scene.run(o, d, dists=max_range.copy(), output=1)
        return res["primID"], res["tfar"], res["Ng"]
