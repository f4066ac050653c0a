"""What `write_sequence` writes opens with the project's KITTI readers and with pykitti."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import invert_se3
from flowcore.kitti.formats import labels_to_boxes, read_odometry_calib, read_tracking_labels
from flowcore.kitti.odometry import KittiOdometrySequence
from flowcore.sim.rig import TWIN_CALIB
from flowcore.sim.twin import write_sequence

N = 3


@pytest.fixture(scope="module")
def written(tmp_path_factory, twin04):
    root = tmp_path_factory.mktemp("twin04")
    write_sequence("04", root, N, 0, progress=False)
    return root


def test_odometry_reader_opens_it(written, twin04):
    seq = KittiOdometrySequence(written, "04")
    assert len(seq) == N
    np.testing.assert_allclose(seq.poses(), twin04.T_world_from_lidar[:N], atol=1e-12)
    np.testing.assert_allclose(
        seq.poses()[0], TWIN_CALIB.T_cam0_from_lidar, atol=1e-12
    )  # pose 0 = identity
    f = seq.frame(1)
    points, _ = twin04.render(1)
    assert f.points_lidar.tobytes() == points.tobytes()
    assert f.timestamp_s == pytest.approx(0.1)
    calib = read_odometry_calib(written / "sequences" / "04" / "calib.txt")
    np.testing.assert_allclose(calib.P2, TWIN_CALIB.P2)
    assert calib.P2[0, 0] == pytest.approx(718.856)


def test_labels_and_ground_truth_files(written, twin04):
    labels = read_tracking_labels(written / "sequences" / "04" / "label_02.txt")
    assert set(labels.frame.tolist()) <= set(range(N))
    T_velo_from_cam = invert_se3(TWIN_CALIB.T_cam0_from_lidar)
    for i in range(N):
        got = labels_to_boxes(labels.for_frame(i), T_velo_from_cam)
        want = twin04.boxes(i)
        order = np.argsort(got.track_id)
        np.testing.assert_array_equal(got.track_id[order], np.sort(want.track_id))
        w = np.argsort(want.track_id)
        np.testing.assert_allclose(got.centre_lidar[order], want.centre_lidar[w], atol=1e-9)
        np.testing.assert_allclose(np.cos(got.yaw_rad[order] - want.yaw_rad[w]), 1.0, atol=1e-9)
    for i in range(N):
        with np.load(written / "sequences" / "04" / "gt" / f"{i:06d}.npz") as z:
            n = (
                len(
                    np.fromfile(
                        written / "sequences" / "04" / "velodyne" / f"{i:06d}.bin", dtype=np.float32
                    )
                )
                // 4
            )
            assert z["instance_id"].shape == (n,) and z["velocity_world"].shape == (n, 3)
            assert np.isnan(z["points_next_lidar"]).all() == (i == N - 1)


def test_pykitti_opens_it(written):
    pykitti = pytest.importorskip("pykitti")
    data = pykitti.odometry(str(written), "04")
    assert len(data.poses) == N
    np.testing.assert_allclose(data.poses[0], np.eye(4), atol=1e-9)
    scan = data.get_velo(2)
    assert scan.shape[1] == 4 and len(scan) > 50_000
    np.testing.assert_allclose(data.calib.T_cam0_velo, TWIN_CALIB.T_cam0_from_lidar, atol=1e-9)


def test_rewriting_a_shorter_sequence_leaves_no_stale_frames(tmp_path):
    write_sequence("04", tmp_path, 3, 0, progress=False, workers=1)
    write_sequence("04", tmp_path, 2, 1, progress=False, workers=1)
    seq = KittiOdometrySequence(tmp_path, "04")
    assert len(seq) == 2 and len(seq.poses()) == 2
    assert not (tmp_path / "sequences" / "04" / "gt" / "000002.npz").exists()
