"""Realism statistics: hand-checkable cases, and the twin against the real KITTI scans."""

from __future__ import annotations

import glob

import numpy as np
import pytest

from flowcore.kitti.velodyne import read_velodyne_bin
from flowcore.sim.lidar import LidarConfig, beam_elevations_deg, ray_directions
from flowcore.sim.realism import compare, figures, ring_of, scan_stats


def test_ring_of_recovers_the_beam_of_noise_free_rays():
    d, ring = ray_directions(LidarConfig())
    pts = np.column_stack([d * 10.0, np.zeros(len(d))])
    assert np.array_equal(ring_of(pts), ring)
    assert beam_elevations_deg(LidarConfig())[0] > beam_elevations_deg(LidarConfig())[-1]


def test_stats_of_a_hand_made_scan():
    # 100 points on the road 5-10 m ahead and 50 on a wall 20 m ahead, 1-3 m above the road
    x = np.linspace(5.0, 9.5, 100)
    road = np.column_stack([x, np.zeros(100), np.full(100, -1.73), np.full(100, 0.3)])
    z = np.linspace(-0.7, 1.2, 50)
    wall = np.column_stack([np.full(50, 20.0), np.linspace(-1, 1, 50), z, np.full(50, 0.5)])
    s = scan_stats(np.concatenate([road, wall]).astype(np.float32))
    assert s.n_points == 150
    assert s.ground_z_m == pytest.approx(-1.73)
    assert s.range_hist[1] == pytest.approx(100 / 150)  # 5-10 m
    assert s.range_hist[4] == pytest.approx(50 / 150)  # 20-30 m
    assert s.intensity_hist.sum() == pytest.approx(1.0)
    assert s.cells_above_0p3m <= 50 and s.cells_above_2m <= s.cells_above_0p3m
    xy = np.concatenate([road, wall])[:, :2].astype(np.float32).astype(np.float64)
    assert s.cells_occupied == len(
        {(int(np.floor((30 - a) / 0.15)), int(np.floor((30 - b) / 0.15))) for a, b in xy}
    )


def test_a_set_compared_with_itself_differs_by_nothing(twin04):
    stats = [scan_stats(twin04.render(i)[0]) for i in (0, 1)]
    out = compare(stats, stats)
    assert all(v["rel_diff"] == 0.0 for v in out["figures"].values())
    assert set(figures(stats)) == set(out["figures"])


def test_twin09_looks_like_the_real_scans(twin09, shared_kitti):
    files = sorted(
        glob.glob(str(shared_kitti / "raw_scans" / "velodyne_points" / "data" / "*.bin"))
    )
    real = [scan_stats(read_velodyne_bin(f)) for f in files]
    twin = [scan_stats(twin09.render(i)[0]) for i in (300, 301)]
    fig = compare(twin, real)["figures"]
    # the twin's point count, ranges and intensities within 20 % of the real ones
    for key in ("points_per_scan", "range_median_m", "intensity_mean", "returns_per_ring_lower"):
        assert abs(fig[key]["rel_diff"]) < 0.2, (key, fig[key])
