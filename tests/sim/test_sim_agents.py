"""Moving agents: enough traffic near the ego, plausible motion, nobody driving through anybody."""

from __future__ import annotations

import numpy as np
from shapely import polygons

from flowcore.sim.agents import box_corners
from flowcore.sim.tracks import LaneGroup, StraightGroup, WalkGroup

EGO_FOOTPRINT = polygons(np.array([[-2.4, -0.95], [2.3, -0.95], [2.3, 0.95], [-2.4, 0.95]]))


def test_several_movers_near_the_ego_and_two_moving_cars_in_most_frames(twin09):
    frames = range(0, len(twin09) - 1, 20)
    cars, movers = [], []
    for i in frames:
        b = twin09.boxes(i)
        p0, p1 = twin09.agent_poses(i), twin09.agent_poses(i + 1)
        speed = np.linalg.norm(p1.centre[b.track_id] - p0.centre[b.track_id], axis=1) / 0.1
        near = np.hypot(b.centre_lidar[:, 0], b.centre_lidar[:, 1]) < 30.0
        moving = near & (speed > 0.5)
        cars.append(int((moving & np.isin(b.cls, ["Car", "Van"])).sum()))
        movers.append(int(moving.sum()))
    assert np.mean(np.array(cars) >= 2) > 0.6
    assert np.mean(np.array(movers) >= 3) > 0.6


def test_traffic_kinds_and_directions(twin09):
    kinds = {type(g) for g in twin09.agents.groups}
    assert {LaneGroup, WalkGroup, StraightGroup} <= kinds
    lanes = [
        g
        for g in twin09.agents.groups
        if isinstance(g, LaneGroup) and g.road is twin09.world.plan.main
    ]
    assert {g.forward for g in lanes} == {True, False}  # with and against the ego
    assert {"Car", "Van", "Cyclist", "Pedestrian"} <= set(twin09.agents.cls)


def test_vehicle_motion_is_smooth_and_bounded(twin09):
    t = np.arange(0, len(twin09)) * 0.1
    p = twin09.agents.poses(t)
    veh = np.isin(twin09.agents.cls, ["Car", "Van"])
    v = np.linalg.norm(np.diff(p.centre[:, veh], axis=0), axis=2) / 0.1
    both = p.alive[1:, veh] & p.alive[:-1, veh]
    assert v[both].max() <= 15.0
    a = np.abs(np.diff(v, axis=0)) / 0.1
    assert a[both[1:] & both[:-1]].max() < 4.0


def test_poses_at_any_time_alone_equal_poses_in_a_batch(twin09):
    t = np.array([0.0, 12.3, 99.9])
    batch = twin09.agents.poses(t)
    for k, tk in enumerate(t):
        one = twin09.agents.poses(float(tk))
        np.testing.assert_array_equal(one.centre, batch.centre[k])
        np.testing.assert_array_equal(one.alive, batch.alive[k])


def test_nobody_overlaps_the_ego_and_vehicles_do_not_overlap(twin09):
    for i in range(0, len(twin09), 10):
        b = twin09.boxes(i)
        if not len(b):
            continue
        polys = polygons(box_corners(b.centre_lidar, b.yaw_rad, b.size_lwh)[:, :4, :2])
        assert not any(p.intersects(EGO_FOOTPRINT) for p in polys), i
        veh = np.flatnonzero(np.isin(b.cls, ["Car", "Van"]))
        for x in veh:
            for y in veh[veh > x]:
                assert not polys[x].intersects(polys[y]), (i, b.track_id[x], b.track_id[y])


def test_boxes_kept_in_blocks_are_those_of_each_frame_alone(twin09):
    """Scenario.boxes evaluates the agents for BOX_BLOCK_FRAMES frames at once and keeps
    them: every frame, at block edges and the last one included, gets exactly the boxes its
    own poses give, as copies a caller may change."""
    import pytest

    from flowcore.sim.scenario import BOX_BLOCK_FRAMES

    n = len(twin09)
    frames = [0, 1, BOX_BLOCK_FRAMES - 1, BOX_BLOCK_FRAMES, 5 * BOX_BLOCK_FRAMES + 3, n - 1]
    for i in frames:
        kept, alone = twin09.boxes(i), twin09.boxes(i, twin09.agent_poses(i))
        assert len(alone) > 0
        for name in ("centre_lidar", "size_lwh", "yaw_rad", "track_id", "cls"):
            np.testing.assert_array_equal(getattr(kept, name), getattr(alone, name))
    b = twin09.boxes(1)
    b.centre_lidar[:] = 1e6
    assert np.abs(twin09.boxes(1).centre_lidar).max() < 1e3
    for bad in (-1, n):
        with pytest.raises(IndexError, match="outside"):
            twin09.boxes(bad)


def test_a_twin_frame_makes_its_boxes_when_first_read(tmp_path, monkeypatch):
    """The twin's frames carry LazyBoxes: opening a frame and gridding its scan computes
    no box; the first read makes exactly the boxes Scenario.boxes gives, once, and a
    pickled copy is plain Boxes with the same values."""
    import pickle

    from flowcore.frame import Boxes, LazyBoxes
    from flowcore.grid import GridSpec, compute_grid
    from flowcore.sim.scenario import Scenario
    from flowcore.sim.twin import TwinSequence

    seq = TwinSequence("04", root=tmp_path)
    made = []
    boxes = Scenario.boxes

    def counting(self, index, poses=None):
        made.append(index)
        return boxes(self, index, poses)

    monkeypatch.setattr(Scenario, "boxes", counting)
    frame = seq.frame(20)
    compute_grid(frame.points_lidar, GridSpec())
    assert isinstance(frame.boxes, LazyBoxes) and not frame.boxes.is_made and made == []
    n = len(frame.boxes)
    assert n > 0 and made == [20] and frame.boxes.is_made
    expected = boxes(seq.scenario, 20)
    for name in ("centre_lidar", "size_lwh", "yaw_rad", "track_id", "cls"):
        np.testing.assert_array_equal(getattr(frame.boxes, name), getattr(expected, name))
    kept = frame.boxes.select(frame.boxes.track_id >= 0)
    assert type(kept) is Boxes and len(kept) == int((expected.track_id >= 0).sum())
    copy = pickle.loads(pickle.dumps(frame.boxes))
    assert type(copy) is Boxes
    np.testing.assert_array_equal(copy.centre_lidar, expected.centre_lidar)
    assert made == [20]  # made once, whatever read it after
