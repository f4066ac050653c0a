"""Same id and seed: same bytes, whatever the order; other ids or seeds: other twins."""

from __future__ import annotations

import numpy as np

from flowcore.sim import build


def test_same_seed_gives_identical_scan_and_truth_bytes(twin04):
    again = build.procedural("04", 0)
    for i in (0, 57):
        p1, g1 = twin04.render(i)
        p2, g2 = again.render(i)
        assert p1.dtype == np.float32 and p1.shape[1] == 4
        assert p1.tobytes() == p2.tobytes()
        for key in ("instance_id", "velocity_world", "points_next_lidar"):
            assert getattr(g1, key).tobytes() == getattr(g2, key).tobytes()


def test_a_frame_does_not_depend_on_what_was_rendered_before(twin04):
    fresh = build.procedural("04", 0)
    alone, _ = fresh.render(120)
    for i in (3, 200, 119):
        twin04.render(i)
    after, _ = twin04.render(120)
    assert alone.tobytes() == after.tobytes()


def test_another_seed_gives_another_scan():
    a = build.procedural_ego_track("04", 0)[1].T_map_from_lidar
    b = build.procedural_ego_track("04", 1)[1].T_map_from_lidar
    assert not np.allclose(a, b)


def test_every_id_has_its_own_route():
    paths = {}
    for seq in range(22):
        plan, ego = build.procedural_ego_track(seq, 0)
        assert ego.n_frames == build.default_length(seq)
        # the path's shape, independent of where it starts: turn angles along it
        step = np.diff(ego.T_map_from_lidar[:, :2, 3], axis=0)
        paths[seq] = (np.round(plan.main.curvature[::200], 6), np.linalg.norm(step, axis=1)[:200])
    for a in range(22):
        for b in range(a + 1, 22):
            same_curves = np.array_equal(paths[a][0][:50], paths[b][0][:50])
            same_speeds = np.allclose(paths[a][1], paths[b][1])
            assert not (same_curves and same_speeds), f"twins {a:02d} and {b:02d} share a route"


def test_lengths_follow_kitti_odometry():
    assert [build.default_length(s) for s in range(11)] == [
        4541,
        1101,
        4661,
        801,
        271,
        2761,
        1101,
        1101,
        4071,
        1591,
        1201,
    ]
    assert all(build.default_length(s) == 1000 for s in range(11, 22))
