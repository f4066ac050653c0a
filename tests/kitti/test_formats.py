"""KITTI readers and writers: the real shared files, hand-made bad files, round trips."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flowcore.conventions import invert_se3, se3_from_xyz_rpy
from flowcore.errors import DataFormatError
from flowcore.frame import Boxes
from flowcore.kitti.formats import (
    OdometryCalib,
    TrackingCalib,
    TrackingLabels,
    boxes_to_labels,
    labels_to_boxes,
    nearest_rigid,
    oxts_to_poses,
    read_calib,
    read_odometry_calib,
    read_oxts,
    read_poses,
    read_poses_indexed,
    read_times,
    read_tracking_calib,
    read_tracking_labels,
    read_velodyne_bin,
    write_odometry_calib,
    write_poses,
    write_poses_tum,
    write_times,
    write_tracking_calib,
    write_tracking_labels,
    write_velodyne_bin,
)

POSE_LINES = {
    "00": 4541, "01": 1101, "02": 4661, "03": 801, "04": 271, "05": 2761,
    "06": 1101, "07": 1101, "08": 4071, "09": 1591, "10": 1201,
}  # fmt: skip
TRACKING_FRAMES = [154, 447, 233, 144, 314, 297, 270, 800, 390, 803, 294,
                   373, 78, 340, 106, 376, 209, 145, 339, 1059, 837]  # fmt: skip
IMAGE_WH = (1242, 375)  # image 2 of tracking sequence 0000


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _raises_at(path: Path, line: int | None, match: str):
    where = re.escape(f"{path}:{line}:" if line is not None else f"{path}:")
    return pytest.raises(DataFormatError, match=f"{where}.*{match}")


def _random_poses(rng, n):
    return np.stack(
        [
            se3_from_xyz_rpy(*rng.uniform(-50, 50, 3), *rng.uniform(-np.pi, np.pi, 3))
            for _ in range(n)
        ]
    )


def _calib_0000(shared_kitti: Path) -> TrackingCalib:
    return read_tracking_calib(shared_kitti / "tracking/training/calib/0000.txt")


# ---------------------------------------------------------------- real files


def test_real_poses_parse_with_documented_line_counts(shared_kitti):
    for seq, n in POSE_LINES.items():
        poses = read_poses(shared_kitti / "poses" / f"{seq}.txt")
        assert poses.shape == (n, 4, 4)
        R = poses[:, :3, :3]
        assert np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max() < 1e-4
        assert np.allclose(np.linalg.det(R), 1.0, atol=1e-4)
        assert np.allclose(poses[0], np.eye(4), atol=1e-6)  # world = camera 0 of frame 0


def test_real_scans_load_with_sensible_values(shared_kitti):
    scans = sorted((shared_kitti / "raw_scans/velodyne_points/data").glob("*.bin"))
    assert len(scans) == 5
    for path in scans:
        pts = read_velodyne_bin(path)
        assert pts.dtype == np.float32 and pts.shape[1] == 4
        assert 120_000 < len(pts) < 125_000
        assert np.isfinite(pts).all()
        assert np.abs(pts[:, :2]).max() < 130  # HDL-64E range
        assert np.abs(pts[:, 2]).max() < 20
        assert -3 < np.percentile(pts[:, 2], 1) and np.percentile(pts[:, 2], 99) < 5
        # the ground 1.73 m below the sensor is the most common height
        hist, edges = np.histogram(pts[:, 2], bins=np.arange(-3, 3.01, 0.1))
        assert -2.2 < edges[np.argmax(hist)] < -1.3
        assert pts[:, 3].min() >= 0 and pts[:, 3].max() <= 1


def test_real_labels_parse_with_documented_count(shared_kitti):
    files = sorted((shared_kitti / "tracking/training/label_02").glob("*.txt"))
    assert len(files) == 21
    labels = [read_tracking_labels(f) for f in files]
    assert sum(len(lab) for lab in labels) == 65_301
    assert sum(int((lab.type == "DontCare").sum()) for lab in labels) == 18_039
    for lab, n in zip(labels, TRACKING_FRAMES, strict=True):
        assert lab.frame.min() >= 0 and lab.frame.max() < n
        assert lab.score is None
        cared = lab.type != "DontCare"
        assert (lab.track_id[cared] >= 0).all() and (lab.track_id[~cared] == -1).all()
        assert (lab.hwl[cared] > 0).all()
        assert (lab.xyz_cam[cared, 2] > -5).all()  # labelled in the front camera


def test_real_calib_parse(shared_kitti):
    files = sorted((shared_kitti / "tracking/training/calib").glob("*.txt"))
    assert len(files) == 21
    for f in files:
        raw = read_calib(f)
        assert set(raw) == {"P0", "P1", "P2", "P3", "R_rect", "Tr_velo_cam", "Tr_imu_velo"}
        c = read_tracking_calib(f)
        T = c.T_rectcam_from_velo
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-5)
        # the lidar sits above (camera -y) and behind (camera -z) camera 0
        lidar_in_cam = T[:3, 3]
        assert lidar_in_cam[1] < 0 and lidar_in_cam[2] < 0 and np.linalg.norm(lidar_in_cam) < 0.5
        # camera z (forward) is lidar x (forward)
        assert T[2, 0] > 0.99


def test_real_oxts_parse_and_pose_path(shared_kitti):
    files = sorted((shared_kitti / "tracking/training/oxts").glob("*.txt"))
    oxts = [read_oxts(f) for f in files]
    assert [len(o) for o in oxts] == TRACKING_FRAMES
    assert sum(TRACKING_FRAMES) == 8008
    poses = oxts_to_poses(oxts[0])
    assert np.allclose(poses[0], np.eye(4))
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    # 154 frames at 10 Hz of slow urban driving: tens of metres, below 15 m/s
    assert 30 < steps.sum() < 200
    assert steps.max() < 1.5
    # the IMU's x axis is forward: the first metres go along +x of frame 0
    assert poses[10, 0, 3] > 3 * abs(poses[10, 1, 3])


def test_real_car_box_lies_ahead_at_ground_height(shared_kitti):
    calib = _calib_0000(shared_kitti)
    labels = read_tracking_labels(shared_kitti / "tracking/training/label_02/0000.txt")
    boxes = labels_to_boxes(labels, invert_se3(calib.T_rectcam_from_velo))
    assert len(boxes) == int((labels.type != "DontCare").sum())
    cars = boxes.select(boxes.cls == "Car")
    assert len(cars) > 100
    z = cars.centre_lidar[:, 2]
    assert -1.3 < np.median(z) < -0.5 and (z > -1.5).all() and (z < 0).all()
    assert (boxes.centre_lidar[:, 0] > 0).all()  # the camera sees forward only
    assert np.allclose(cars.size_lwh, labels.hwl[labels.type == "Car"][:, ::-1])


def test_real_car_driving_ahead_has_zero_yaw(shared_kitti):
    calib = _calib_0000(shared_kitti)
    T_velo_from_rectcam = invert_se3(calib.T_rectcam_from_velo)
    for seq in ("0000", "0001", "0005"):
        labels = read_tracking_labels(shared_kitti / f"tracking/training/label_02/{seq}.txt")
        labels = labels.select(labels.type != "DontCare")
        boxes = labels_to_boxes(labels, T_velo_from_rectcam)
        # rotation_y = -pi/2 heads along camera z, which is lidar x
        ahead = np.abs(_wrap(labels.rotation_y + np.pi / 2)) < 0.01
        assert ahead.any()
        assert np.abs(boxes.yaw_rad[ahead]).max() < 0.03
        # in general yaw = -rotation_y - pi/2 up to the ~1 deg calibration tilt
        assert np.abs(_wrap(boxes.yaw_rad + labels.rotation_y + np.pi / 2)).max() < 0.03


def test_labels_to_boxes_by_hand():
    # camera x right, y down, z forward -> lidar -y, -z, x; lidar origin 0.3 m behind camera
    T_velo_from_rectcam = np.array(
        [[0, 0, 1, 0.3], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=float
    )
    labels = TrackingLabels(
        frame=np.array([4, 4]),
        track_id=np.array([7, -1]),
        type=np.array(["Car", "DontCare"], dtype=object),
        truncated=np.zeros(2),
        occluded=np.zeros(2, dtype=np.int64),
        alpha=np.zeros(2),
        bbox=np.zeros((2, 4)),
        hwl=np.array([[1.5, 1.6, 4.0], [-1, -1, -1]]),
        xyz_cam=np.array([[2.0, 1.5, 10.0], [-1000, -1000, -1000]]),
        rotation_y=np.array([0.0, -10.0]),
    )
    boxes = labels_to_boxes(labels, T_velo_from_rectcam)
    assert len(boxes) == 1  # DontCare dropped
    np.testing.assert_allclose(boxes.centre_lidar, [[10.3, -2.0, -0.75]])
    np.testing.assert_allclose(boxes.size_lwh, [[4.0, 1.6, 1.5]])
    np.testing.assert_allclose(boxes.yaw_rad, [-np.pi / 2])  # heading along camera x = lidar -y
    assert boxes.track_id.tolist() == [7] and boxes.cls.tolist() == ["Car"]


def test_boxes_to_labels_to_boxes_is_exact(shared_kitti):
    calib = _calib_0000(shared_kitti)
    rng = np.random.default_rng(0)
    k = 200
    boxes = Boxes(
        centre_lidar=np.column_stack([rng.uniform(-40, 40, (k, 2)), rng.uniform(-2, 1, k)]),
        size_lwh=rng.uniform(0.5, 10, (k, 3)),
        yaw_rad=rng.uniform(-np.pi, np.pi, k),
        track_id=np.arange(k),
        cls=rng.choice(["Car", "Van", "Pedestrian", "Cyclist"], k).astype(object),
    )
    labels = boxes_to_labels(3, boxes, calib.T_rectcam_from_velo, calib.P2, IMAGE_WH)
    assert (labels.frame == 3).all() and len(labels) == k
    assert (labels.truncated == 0).all() and (labels.occluded == 0).all()
    assert (np.abs(labels.rotation_y) <= np.pi).all() and (np.abs(labels.alpha) <= np.pi).all()
    back = labels_to_boxes(labels, np.linalg.inv(calib.T_rectcam_from_velo))
    np.testing.assert_allclose(back.centre_lidar, boxes.centre_lidar, atol=1e-9)
    np.testing.assert_allclose(back.size_lwh, boxes.size_lwh, atol=1e-12)
    np.testing.assert_allclose(_wrap(back.yaw_rad - boxes.yaw_rad), 0, atol=1e-9)
    assert back.track_id.tolist() == boxes.track_id.tolist()
    assert back.cls.tolist() == boxes.cls.tolist()


def test_real_labels_to_boxes_to_labels(shared_kitti):
    calib = _calib_0000(shared_kitti)
    labels = read_tracking_labels(shared_kitti / "tracking/training/label_02/0000.txt")
    labels = labels.select(labels.type != "DontCare")
    boxes = labels_to_boxes(labels, np.linalg.inv(calib.T_rectcam_from_velo))
    again = boxes_to_labels(0, boxes, calib.T_rectcam_from_velo, calib.P2, IMAGE_WH)
    np.testing.assert_allclose(again.xyz_cam, labels.xyz_cam, atol=1e-9)
    np.testing.assert_allclose(again.hwl, labels.hwl, atol=1e-12)
    np.testing.assert_allclose(_wrap(again.rotation_y - labels.rotation_y), 0, atol=1e-9)
    # alpha follows KITTI's own to a fraction of a degree
    assert np.median(np.abs(_wrap(again.alpha - labels.alpha))) < 1e-3
    assert np.percentile(np.abs(_wrap(again.alpha - labels.alpha)), 95) < 0.01
    # the 2D box of fully visible cars is the projected 3D box to a pixel or two (people's
    # annotated 2D boxes hug the body, not the 3D box)
    cars = (labels.type == "Car") & (labels.truncated == 0) & (labels.occluded == 0)
    err = np.abs(again.bbox - labels.bbox)[cars]
    assert cars.sum() > 50 and np.median(err) < 1.5 and np.percentile(err, 90) < 5


def test_bbox_of_boxes_out_of_view_and_partly_behind(shared_kitti):
    calib = _calib_0000(shared_kitti)
    boxes = Boxes(
        centre_lidar=np.array([[-10.0, 0, -0.9], [0.5, 0.0, -0.9], [20.0, 0, -0.9]]),
        size_lwh=np.array([[4.0, 1.8, 1.5], [4.0, 1.8, 1.5], [4.0, 1.8, 1.5]]),
        yaw_rad=np.zeros(3),
        track_id=np.arange(3),
        cls=np.array(["Car"] * 3, dtype=object),
    )
    lab = boxes_to_labels(0, boxes, calib.T_rectcam_from_velo, calib.P2, IMAGE_WH)
    assert lab.bbox[0].tolist() == [-1, -1, -1, -1]  # behind the car
    # straddling the camera: its visible part fills the image bottom, clipped to the image
    left, top, right, bottom = lab.bbox[1]
    assert left == 0 and right == IMAGE_WH[0] - 1 and bottom == IMAGE_WH[1] - 1 and top > 0
    left, top, right, bottom = lab.bbox[2]  # 20 m ahead: a small box near the principal point
    assert 0 < left < calib.P2[0, 2] < right < IMAGE_WH[0] and 0 < top < bottom < IMAGE_WH[1]
    bus = Boxes(
        boxes.centre_lidar,
        boxes.size_lwh,
        boxes.yaw_rad,
        boxes.track_id,
        np.array(["Bus"] * 3, dtype=object),
    )
    with pytest.raises(ValueError, match="Bus"):
        boxes_to_labels(0, bus, calib.T_rectcam_from_velo, calib.P2, IMAGE_WH)


# ---------------------------------------------------------------- bad files


def test_bin_of_17_bytes(tmp_path):
    p = tmp_path / "000000.bin"
    p.write_bytes(b"\0" * 17)
    with _raises_at(p, None, "17 bytes is not a multiple of 16"):
        read_velodyne_bin(p)


def test_bin_with_nan_point_names_it(tmp_path):
    p = tmp_path / "000000.bin"
    pts = np.ones((5, 4), np.float32)
    pts[3, 1] = np.nan
    pts.tofile(p)
    with _raises_at(p, None, "point 3 is not finite"):
        read_velodyne_bin(p)
    with pytest.raises(ValueError, match="point 3"):
        write_velodyne_bin(tmp_path / "x.bin", pts)


def test_bin_empty_and_missing(tmp_path):
    p = tmp_path / "empty.bin"
    p.write_bytes(b"")
    pts = read_velodyne_bin(p)
    assert pts.shape == (0, 4) and pts.dtype == np.float32
    with _raises_at(tmp_path / "nope.bin", None, "does not exist"):
        read_velodyne_bin(tmp_path / "nope.bin")
    with pytest.raises(ValueError, match=r"\(5, 3\)"):
        write_velodyne_bin(tmp_path / "x.bin", np.zeros((5, 3), np.float32))


def _pose_line(T) -> str:
    return " ".join(f"{v:.6e}" for v in T[:3].ravel())


def test_pose_line_with_11_numbers(tmp_path):
    p = tmp_path / "00.txt"
    p.write_text(_pose_line(np.eye(4)) + "\n" + " ".join(["0"] * 11) + "\n")
    with _raises_at(p, 2, "expected 12 numbers.*got 11"):
        read_poses(p)
    with _raises_at(p, 2, "got 11"):
        read_poses_indexed(p)


def test_pose_bad_values(tmp_path):
    p = tmp_path / "00.txt"
    p.write_text(_pose_line(np.eye(4)).replace("0.000000e+00", "zero", 1) + "\n")
    with _raises_at(p, 1, "field 2 is not a number: 'zero'"):
        read_poses(p)
    p.write_text(_pose_line(np.eye(4)) + "\n" + _pose_line(np.diag([2.0, 1, 1, 1])) + "\n")
    with _raises_at(p, 2, "not orthonormal"):
        read_poses(p)
    p.write_text(_pose_line(np.diag([1.0, 1, -1, 1])) + "\n")
    with _raises_at(p, 1, "reflection"):
        read_poses(p)
    p.write_text(_pose_line(np.eye(4)) + "\n\n" + _pose_line(np.eye(4)) + "\n")
    with _raises_at(p, 2, "empty line"):
        read_poses(p)
    p.write_text(_pose_line(np.eye(4)).replace("1.000000e+00", "nan", 1) + "\n")
    with _raises_at(p, 1, "not finite"):
        read_poses(p)


def test_poses_indexed_13_columns(tmp_path):
    p = tmp_path / "est.txt"
    p.write_text(f"0 {_pose_line(np.eye(4))}\n5 {_pose_line(np.eye(4))}\n")
    idx, poses = read_poses_indexed(p)
    assert idx.tolist() == [0, 5] and idx.dtype == np.int64 and poses.shape == (2, 4, 4)
    with _raises_at(p, 1, "expected 12 numbers.*got 13"):
        read_poses(p)
    p.write_text(f"3 {_pose_line(np.eye(4))}\n2 {_pose_line(np.eye(4))}\n")
    with _raises_at(p, 2, "frame index 2"):
        read_poses_indexed(p)
    p.write_text(f"0 {_pose_line(np.eye(4))}\n{_pose_line(np.eye(4))}\n")
    with _raises_at(p, 2, "expected 13 numbers like the first line, got 12"):
        read_poses_indexed(p)
    p.write_text(_pose_line(np.eye(4)) + "\n" + _pose_line(np.eye(4)) + "\n")
    assert read_poses_indexed(p)[0].tolist() == [0, 1]


def _label_line(fields=17, cls="Car") -> str:
    base = f"0 1 {cls} 0 0 -1.5 100 120 200 180 1.5 1.6 4.0 1.0 1.6 12.0 -1.6"
    return (
        base + (" 0.9" if fields == 18 else "") if fields >= 17 else " ".join(base.split()[:fields])
    )


def test_label_line_with_16_fields(tmp_path):
    p = tmp_path / "0000.txt"
    p.write_text(_label_line() + "\n" + _label_line(16) + "\n")
    with _raises_at(p, 2, "expected 17 fields.*got 16"):
        read_tracking_labels(p)


def test_label_unknown_class_and_scores(tmp_path):
    p = tmp_path / "0000.txt"
    p.write_text(_label_line(cls="Bus") + "\n")
    with _raises_at(p, 1, "unknown class 'Bus'"):
        read_tracking_labels(p)
    p.write_text(_label_line(18) + "\n" + _label_line(18, cls="Person_sitting") + "\n")
    lab = read_tracking_labels(p)
    assert lab.score.tolist() == [0.9, 0.9] and lab.type.tolist() == ["Car", "Person_sitting"]
    p.write_text(_label_line(18) + "\n" + _label_line(17) + "\n")
    with _raises_at(p, 2, "expected 18 fields like the first line"):
        read_tracking_labels(p)
    p.write_text("x" + _label_line()[1:] + "\n")
    with _raises_at(p, 1, "frame is not an integer"):
        read_tracking_labels(p)
    p.write_text("")
    assert len(read_tracking_labels(p)) == 0


def test_calib_missing_keys(tmp_path):
    p = tmp_path / "calib.txt"
    row = " ".join(["1.0"] * 12)
    p.write_text("".join(f"P{i}: {row}\n" for i in range(4)))
    with _raises_at(p, None, "missing key 'Tr'"):
        read_odometry_calib(p)
    p.write_text(f"P0: {row}\nP1: {row}\nP3: {row}\nR_rect {row[:35]}\n")
    with _raises_at(p, None, "missing key 'P2'"):
        read_tracking_calib(p)
    p.write_text(f"P0: {row}\nP1 1.0 oops\n")
    with _raises_at(p, 2, "field 2 is not a number: 'oops'"):
        read_calib(p)
    p.write_text(f"P0: {row}\nP0: {row}\n")
    with _raises_at(p, 2, "given twice"):
        read_calib(p)
    p.write_text("".join(f"P{i}: {row}\n" for i in range(4)) + "Tr: 1 0 0\n")
    with _raises_at(p, None, "'Tr' has 3 numbers, expected 12"):
        read_odometry_calib(p)


def test_times_and_oxts_bad_lines(tmp_path):
    p = tmp_path / "times.txt"
    p.write_text("0.0\n0.1 0.2\n")
    with _raises_at(p, 2, "expected 1 number"):
        read_times(p)
    p.write_text("0.0\n0.2\n0.1\n")
    with _raises_at(p, 3, "before the previous"):
        read_times(p)
    p = tmp_path / "oxts.txt"
    p.write_text(" ".join(["0"] * 30) + "\n" + " ".join(["0"] * 29) + "\n")
    with _raises_at(p, 2, "expected 30 numbers, got 29"):
        read_oxts(p)


# ---------------------------------------------------------------- round trips


def test_bin_round_trip_is_exact_and_atomic(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(1000, 4)).astype(np.float32)
    p = write_velodyne_bin(tmp_path / "seq" / "000000.bin", pts)
    np.testing.assert_array_equal(read_velodyne_bin(p), pts)
    with pytest.raises(ValueError):
        write_velodyne_bin(p, np.full((2, 4), np.inf, np.float32))
    np.testing.assert_array_equal(read_velodyne_bin(p), pts)  # a failed write leaves the file
    assert [f.name for f in p.parent.iterdir()] == ["000000.bin"]  # no temp files left


def test_poses_round_trip_is_exact(tmp_path):
    poses = _random_poses(np.random.default_rng(2), 20)
    p = write_poses(tmp_path / "poses" / "00.txt", poses)
    np.testing.assert_array_equal(read_poses(p), poses)
    assert all(len(line.split()) == 12 for line in p.read_text().splitlines())
    with pytest.raises(ValueError, match="not orthonormal"):
        write_poses(p, poses @ np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError, match=r"\(20, 3, 4\)"):
        write_poses(p, poses[:, :3])


def test_poses_tum(tmp_path):
    poses = _random_poses(np.random.default_rng(3), 10)
    t = np.arange(10) * 0.1
    p = write_poses_tum(tmp_path / "traj.tum", t, poses)
    rows = np.loadtxt(p)
    assert rows.shape == (10, 8)
    np.testing.assert_allclose(rows[:, 0], t)
    np.testing.assert_allclose(rows[:, 1:4], poses[:, :3, 3])
    assert (rows[:, 7] >= 0).all()
    np.testing.assert_allclose(
        Rotation.from_quat(rows[:, 4:8]).as_matrix(), poses[:, :3, :3], atol=1e-12
    )
    with pytest.raises(ValueError, match="timestamps_s"):
        write_poses_tum(p, t[:5], poses)


def test_odometry_calib_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    calib = OdometryCalib(*rng.normal(size=(4, 3, 4)), T_cam0_from_lidar=_random_poses(rng, 1)[0])
    p = write_odometry_calib(tmp_path / "calib.txt", calib)
    back = read_odometry_calib(p)
    for name in ("P0", "P1", "P2", "P3", "T_cam0_from_lidar"):
        np.testing.assert_array_equal(getattr(back, name), getattr(calib, name))
    with pytest.raises(ValueError, match=r"OdometryCalib.P1 has shape \(3, 3\)"):
        OdometryCalib(calib.P0, calib.P1[:, :3], calib.P2, calib.P3, calib.T_cam0_from_lidar)


def test_tracking_calib_round_trip(shared_kitti, tmp_path):
    src = shared_kitti / "tracking/training/calib/0000.txt"
    calib = read_tracking_calib(src)
    p = write_tracking_calib(tmp_path / "calib" / "0000.txt", calib)
    back = read_tracking_calib(p)
    for name in ("P0", "P1", "P2", "P3", "R_rect", "T_cam_from_velo", "T_velo_from_imu"):
        np.testing.assert_array_equal(getattr(back, name), getattr(calib, name))
    assert [line.split()[0] for line in p.read_text().splitlines()] == [
        line.split()[0] for line in src.read_text().splitlines()
    ]
    np.testing.assert_array_equal(read_calib(p)["Tr_velo_cam"], read_calib(src)["Tr_velo_cam"])


def test_labels_round_trip(shared_kitti, tmp_path):
    src = shared_kitti / "tracking/training/label_02/0000.txt"
    labels = read_tracking_labels(src)
    p = write_tracking_labels(tmp_path / "label_02" / "0000.txt", labels)
    back = read_tracking_labels(p)
    for name in (
        "frame",
        "track_id",
        "type",
        "truncated",
        "occluded",
        "alpha",
        "bbox",
        "hwl",
        "xyz_cam",
        "rotation_y",
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(labels, name))
    # integer columns stay integers, as the devkit reads them
    assert src.read_text().splitlines()[2].split()[:5] == p.read_text().splitlines()[2].split()[:5]
    assert len(labels.for_frame(0)) == int((labels.frame == 0).sum()) > 0
    assert len(labels.for_frame(10_000)) == 0


def test_labels_with_scores_round_trip(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text(_label_line(18) + "\n")
    lab = read_tracking_labels(p)
    back = read_tracking_labels(write_tracking_labels(tmp_path / "b.txt", lab))
    assert back.score.tolist() == [0.9]
    bad = TrackingLabels(**{**lab.__dict__, "type": np.array(["Bus"], dtype=object)})
    with pytest.raises(ValueError, match="Bus"):
        write_tracking_labels(tmp_path / "c.txt", bad)


def test_times_round_trip(tmp_path):
    t = np.cumsum(np.random.default_rng(5).uniform(0.09, 0.11, 50))
    p = write_times(tmp_path / "times.txt", t)
    np.testing.assert_array_equal(read_times(p), t)
    with pytest.raises(ValueError, match="must not decrease"):
        write_times(p, t[::-1])


def test_per_frame_labels_concatenate_into_one_file(shared_kitti, tmp_path):
    """How the twin writes label_02: boxes_to_labels per frame, one file per sequence."""
    calib = _calib_0000(shared_kitti)
    boxes = Boxes(
        centre_lidar=np.array([[10.0, 2.0, -0.9], [15.0, -3.0, -0.8]]),
        size_lwh=np.array([[4.0, 1.8, 1.5], [0.8, 0.6, 1.8]]),
        yaw_rad=np.array([0.1, -2.0]),
        track_id=np.array([0, 1]),
        cls=np.array(["Car", "Pedestrian"], dtype=object),
    )
    parts = [
        boxes_to_labels(i, boxes, calib.T_rectcam_from_velo, calib.P2, IMAGE_WH) for i in range(3)
    ]
    p = write_tracking_labels(tmp_path / "0000.txt", TrackingLabels.concat(parts))
    back = read_tracking_labels(p)
    assert back.frame.tolist() == [0, 0, 1, 1, 2, 2]
    np.testing.assert_array_equal(back.for_frame(2).xyz_cam, parts[2].xyz_cam)
    assert len(TrackingLabels.concat([])) == 0


def test_nearest_rigid_projects_onto_rotations():
    T = se3_from_xyz_rpy(1, 2, 3, 0.1, -0.2, 0.3)
    np.testing.assert_allclose(nearest_rigid(T), T, atol=1e-15)
    noisy = T.copy()
    noisy[:3, :3] += 1e-4 * np.random.default_rng(6).normal(size=(3, 3))
    R = nearest_rigid(noisy)[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-3)
    np.testing.assert_array_equal(nearest_rigid(noisy)[:3, 3], T[:3, 3])
