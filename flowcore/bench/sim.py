"""``flowviz bench sim``: twin scans per second, and how real the scans look.

Speed: consecutive frames of twin 09 rendered and written (scan, ground truth, marker)
into a temporary KITTI layout as ``flowviz simulate`` does (one worker process per core),
the median over ``repeats`` consecutive runs of ``frames_per_run`` frames each, tile
building included (``scans_per_s_overall``: all frames over all the time); then the same
in a single process (``*_single_process``). The reference is the
target of 10 scans/s on a 2-core CPU; ``ratio`` is scans/s over it. Opening the twin
(town, traffic) is timed separately.

Realism: :func:`flowcore.sim.realism.compare` of 16 frames spread over twin 09 against
the real KITTI scans in the shared data; null with a reason when they are absent.
"""

from __future__ import annotations

import glob
import os
import statistics
import tempfile
import time

import numpy as np

TARGET_SCANS_PER_S = 10.0


def _speed(repeats: int, frames_per_run: int) -> dict:
    from flowcore.sim import build
    from flowcore.sim.cache import TwinLayout
    from flowcore.sim.parallel import default_workers, render_frames

    t0 = time.perf_counter()
    scenario = build.procedural("09", 0)
    open_s = time.perf_counter() - t0
    out = {"open_twin_s": open_s, "frames_per_run": frames_per_run, "repeats": repeats}
    # worker processes first: they must fork before this process has used Embree. One
    # call for all frames, as `flowviz simulate` makes (each worker builds its own tiles);
    # a run's time is that between the completions of its first and last frame.
    for key, workers in (("", default_workers()), ("_single_process", 1)):
        n = repeats * frames_per_run
        done: list[float] = []
        with tempfile.TemporaryDirectory(prefix="flowviz-bench-sim-") as tmp:
            layout = TwinLayout(tmp, scenario.name)
            cpu = time.process_time()
            t = time.perf_counter()
            render_frames(
                scenario,
                layout,
                range(200, 200 + n),
                workers=workers,
                on_done=lambda i, done=done: done.append(time.perf_counter()),
            )
        marks = [t] + done[frames_per_run - 1 :: frames_per_run]
        per_scan = [(b - a) / frames_per_run for a, b in zip(marks[:-1], marks[1:], strict=False)]
        out[f"scans_per_s{key}"] = 1.0 / statistics.median(per_scan)
        out[f"scans_per_s_overall{key}"] = n / (done[-1] - t)
        out[f"ms_per_scan_runs{key}"] = [round(1000.0 * x, 2) for x in per_scan]
        out[f"workers{key}"] = workers
        if workers == 1:
            # CPU time per scan: what the scan costs whatever else loads the machine
            out["cpu_ms_per_scan_single_process"] = 1000.0 * (time.process_time() - cpu) / n
    out.update(
        {
            "reference": f"target {TARGET_SCANS_PER_S:g} scans/s on a 2-core CPU",
            "ratio": out["scans_per_s"] / TARGET_SCANS_PER_S,
            "cpu_count": os.cpu_count(),
            "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        }
    )
    return out


def _realism(n_twin: int = 16) -> dict:
    from flowcore.kitti.velodyne import read_velodyne_bin
    from flowcore.paths import shared_data_dir
    from flowcore.sim import build
    from flowcore.sim.realism import compare, scan_stats

    root = shared_data_dir()
    pattern = (
        None
        if root is None
        else str(root / "kitti" / "raw_scans" / "velodyne_points" / "data" / "*.bin")
    )
    files = sorted(glob.glob(pattern)) if pattern else []
    if not files:
        return {
            "realism": None,
            "realism_reason": "shared KITTI raw scans absent (../shared/data or $FLOWVIZ_SHARED_DATA)",
        }
    scenario = build.procedural("09", 0)
    frames = np.linspace(0, len(scenario) - 1, n_twin).round().astype(int).tolist()
    twin = [scan_stats(scenario.render(i)[0]) for i in frames]
    real = [scan_stats(read_velodyne_bin(f)) for f in files]
    out = compare(twin, real)
    out["twin_frames"] = frames
    out["real_files"] = [os.path.basename(f) for f in files]
    worst = max(abs(v["rel_diff"]) for v in out["figures"].values() if v["rel_diff"] is not None)
    return {"realism": out, "realism_max_abs_rel_diff": worst, "realism_reason": None}


def run(*, repeats: int = 3, frames_per_run: int = 40, realism_frames: int = 16) -> dict:
    """Speed and realism of twin 09 (see the module docstring)."""
    if repeats < 1 or frames_per_run < 1 or realism_frames < 1:
        raise ValueError(
            f"repeats, frames_per_run and realism_frames must be >= 1, got {repeats}, {frames_per_run}, {realism_frames}"
        )
    out = {"bench": "sim", "twin": "09"}
    out.update(_speed(repeats, frames_per_run))
    out.update(_realism(realism_frames))
    return out
