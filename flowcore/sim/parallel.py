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

from flowcore.sim.cache import FrameWriter, TwinLayout, write_frame
from flowcore.sim.scenario import Scenario

_JOB: tuple[Scenario, TwinLayout, int | None] | None = None  # set in the parent before forking


def default_workers() -> int:
    """One worker per core, at most 4 (memory: each holds its own tiles and scenes)."""
    return max(1, min(4, os.cpu_count() or 1))


def _init_worker() -> None:
    from flowcore.sim import raycast

    raycast.set_threads(1)


def _render_one(i: int) -> int:
    scenario, layout, last = _JOB
    write_frame(layout, i, *scenario.render(i, last_index=last))
    return i


def render_frames(
    scenario: Scenario,
    layout: TwinLayout,
    indices: Iterable[int],
    *,
    last_index: int | None = None,
    workers: int | None = None,
    on_done: Callable[[int], None] = lambda i: None,
) -> None:
    """Render and write ``indices`` into ``layout``; ``on_done(i)`` after each frame (any order)."""
    global _JOB
    indices = list(indices)
    n = default_workers() if workers is None else max(1, int(workers))
    from flowcore.sim.raycast import embree_started

    forkable = "fork" in mp.get_all_start_methods() and not embree_started()
    if n == 1 or len(indices) < 2 or not forkable:
        with FrameWriter(layout) as writer:
            for i in indices:
                writer.write(i, *scenario.render(i, last_index=last_index))
                on_done(i)
        return
    # tile meshes are plain arrays: build the first ones here, the workers inherit them
    scenario.world.warm(scenario.T_map_from_lidar[indices[:64], :3, 3])
    _JOB = (scenario, layout, last_index)
    try:
        with mp.get_context("fork").Pool(min(n, len(indices)), initializer=_init_worker) as pool:
            for i in pool.imap_unordered(_render_one, indices, chunksize=2):
                on_done(i)
    finally:
        _JOB = None
