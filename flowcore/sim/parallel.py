"""Rendering and writing many frames on all cores: forked worker processes.

Frames are independent, so N processes each render and write every N-th frame. The
scenario is built once in the parent and inherited by ``fork`` (copy-on-write); each worker
casts on a single thread (the processes already fill the cores). Embree's thread pool
does not survive a fork, so a process that has already cast rays (built an Embree scene)
renders in-process instead, as it does without ``fork`` (not Linux) or with one worker:
then writing overlaps rendering on a thread. The files do not depend on the path taken.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

from flowcore.sim.cache import FrameWriter, TwinLayout, write_camera_frame, write_frame
from flowcore.sim.scenario import Scenario

if TYPE_CHECKING:
    from flowcore.sim.camera import CameraConfig

# set in the parent before forking
_JOB: tuple[Scenario, TwinLayout, int | None, CameraConfig | None] | None = None


def default_workers() -> int:
    """One worker per core, at most 4 (memory: each holds its own tiles and scenes)."""
    return max(1, min(4, os.cpu_count() or 1))


def _init_worker() -> None:
    from flowcore.sim import raycast

    raycast.set_threads(1)


def _render_one(i: int) -> int:
    scenario, layout, last, camera = _JOB
    write_frame(layout, i, *scenario.render(i, last_index=last))
    if camera is not None:
        write_camera_frame(layout, i, *_render_camera(scenario, i, camera, last), camera.key())
    return i


def _render_camera(scenario: Scenario, i: int, camera: CameraConfig, last: int | None):
    from flowcore.sim.camera import render_camera

    return render_camera(scenario, i, camera, last_index=last)


def render_frames(
    scenario: Scenario,
    layout: TwinLayout,
    indices: Iterable[int],
    *,
    last_index: int | None = None,
    workers: int | None = None,
    on_done: Callable[[int], None] = lambda i: None,
    camera: CameraConfig | None = None,
) -> None:
    """Render and write ``indices`` into ``layout``; ``on_done(i)`` after each frame (any order).

    With ``camera``, each frame's ``image_2`` and camera ground truth are written too.
    """
    global _JOB
    indices = list(indices)
    n = default_workers() if workers is None else max(1, int(workers))
    from flowcore.sim.raycast import embree_started

    forkable = "fork" in mp.get_all_start_methods() and not embree_started()
    if n == 1 or len(indices) < 2 or not forkable:
        with FrameWriter(layout) as writer:
            for i in indices:
                writer.write(i, *scenario.render(i, last_index=last_index))
                if camera is not None:
                    image, gt = _render_camera(scenario, i, camera, last_index)
                    writer.write_camera(i, image, gt, camera.key())
                on_done(i)
        return
    # tile meshes are plain arrays: build the first ones here, the workers inherit them
    scenario.world.warm(scenario.T_map_from_lidar[indices[:64], :3, 3])
    _JOB = (scenario, layout, last_index, camera)
    try:
        with mp.get_context("fork").Pool(min(n, len(indices)), initializer=_init_worker) as pool:
            for i in pool.imap_unordered(_render_one, indices, chunksize=2):
                on_done(i)
    finally:
        _JOB = None
