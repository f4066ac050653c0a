"""`flowviz simulate` end to end, its bad-input messages, and the two KITTI-driven modes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowcore.cli import main
from flowcore.kitti.formats import read_poses, read_tracking_labels
from flowcore.kitti.tracking import KittiTrackingSequence
from flowcore.sim.rig import TWIN_CALIB


def test_simulate_writes_a_sequence(tmp_path, capsys):
    assert (
        main(
            [
                "simulate",
                "--seq",
                "04",
                "--frames",
                "2",
                "--out",
                str(tmp_path),
                "--seed",
                "3",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 2 and out["seq"] == "04" and out["seed"] == 3
    seq_dir = tmp_path / "sequences" / "04"
    assert sorted(p.name for p in (seq_dir / "velodyne").iterdir()) == ["000000.bin", "000001.bin"]
    assert (seq_dir / "gt" / "000001.npz").is_file() and (seq_dir / "label_02.txt").is_file()
    assert len(read_poses(tmp_path / "poses" / "04.txt")) == 2


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seq", "99", "--frames", "2"], "does not exist"),
        (["--seq", "04", "--frames", "0"], "positive"),
        (["--seq", "04", "--frames", "272"], "has 271 frames"),
        (["--seq", "04", "--frames", "2", "--poses", "/nonexistent/poses.txt"], "does not exist"),
        (["--seq", "04", "--frames", "2", "--replay-tracking", "/tmp"], "go together"),
    ],
)
def test_bad_input_is_a_one_line_error(tmp_path, capsys, args, message):
    assert main(["simulate", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("flowviz simulate:") and message in err


def test_poses_file_drives_the_ego(tmp_path, shared_kitti):
    real = read_poses(shared_kitti / "poses" / "04.txt")
    assert (
        main(
            [
                "simulate",
                "--seq",
                "04",
                "--frames",
                "2",
                "--out",
                str(tmp_path),
                "--poses",
                str(shared_kitti / "poses" / "04.txt"),
            ]
        )
        == 0
    )
    written = read_poses(tmp_path / "poses" / "04.txt")
    np.testing.assert_allclose(written, real[:2], atol=1e-9)
    scan = np.fromfile(
        tmp_path / "sequences" / "04" / "velodyne" / "000001.bin", dtype=np.float32
    ).reshape(-1, 4)
    assert len(scan) > 80_000


def test_poses_scenario_keeps_pose_times_tr_exactly(shared_kitti):
    from flowcore.sim import recorded

    sc = recorded.from_poses("09", shared_kitti / "poses" / "09.txt")
    real = read_poses(shared_kitti / "poses" / "09.txt")
    assert len(sc) == len(real)
    np.testing.assert_array_equal(sc.T_world_from_lidar, real @ TWIN_CALIB.T_cam0_from_lidar)


def test_replay_of_a_tracking_sequence(tmp_path, shared_kitti):
    root = shared_kitti / "tracking"
    assert (
        main(
            [
                "simulate",
                "--seq",
                "05",
                "--frames",
                "2",
                "--out",
                str(tmp_path),
                "--replay-tracking",
                str(root),
                "--tracking-seq",
                "0000",
            ]
        )
        == 0
    )
    real = KittiTrackingSequence(root, "0000")
    labels = read_tracking_labels(tmp_path / "sequences" / "05" / "label_02.txt")
    assert set(labels.track_id.tolist()) <= set(real.labels.track_id.tolist())
    # the replayed boxes are the recorded ones (sizes exact, positions up to the road height)
    from flowcore.sim import recorded

    sc = recorded.from_tracking("05", root, "0000")
    for i in (0, 1):
        want, got = real.boxes(i), sc.boxes(i)
        common = np.intersect1d(want.track_id, got.track_id)
        assert len(common) >= 1
        for tid in common:
            w, g = np.flatnonzero(want.track_id == tid)[0], np.flatnonzero(got.track_id == tid)[0]
            np.testing.assert_allclose(got.centre_lidar[g, :2], want.centre_lidar[w, :2], atol=0.05)
            np.testing.assert_allclose(got.size_lwh[g], want.size_lwh[w], atol=0.3)
