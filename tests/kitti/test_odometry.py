"""KittiOdometrySequence on small sequences written with the project's writers."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from flowcore.conventions import se3_from_xyz_rpy
from flowcore.errors import DataFormatError, SequenceNotFoundError
from flowcore.kitti import KittiOdometrySequence, open_kitti
from flowcore.kitti.formats import (
    OdometryCalib,
    read_velodyne_bin,
    write_odometry_calib,
    write_poses,
    write_times,
    write_velodyne_bin,
)

# Calibration of the kind of KITTI odometry 00-02: P2 carries the baseline in P2[0, 3] only.
K = np.array([[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
T_CAM0_FROM_LIDAR = np.array(
    [
        [0.0, -1, 0, -0.004],
        [0, 0, -1, -0.076],
        [1, 0, 0, -0.272],
        [0, 0, 0, 1],
    ]
)


def _P(tx_px: float) -> np.ndarray:
    return np.column_stack([K, [tx_px, 0, 0]])


CALIB = OdometryCalib(_P(0), _P(-386.1448), _P(45.38225), _P(-337.2877), T_CAM0_FROM_LIDAR)


def _write_sequence(
    root: Path, seq: str = "09", *, n: int = 3, image: bool = False, poses: bool = True
):
    """A small odometry sequence; returns (points per frame, T_world_from_cam0)."""
    rng = np.random.default_rng(int(seq))
    d = root / "sequences" / seq
    scans = [rng.normal(scale=10, size=(50 + i, 4)).astype(np.float32) for i in range(n)]
    for i, pts in enumerate(scans):
        write_velodyne_bin(d / "velodyne" / f"{i:06d}.bin", pts)
        if image:
            bgr = np.zeros((6, 8, 3), np.uint8)
            bgr[..., 0] = 200  # blue in OpenCV's order
            (d / "image_2").mkdir(exist_ok=True)
            cv2.imwrite(str(d / "image_2" / f"{i:06d}.png"), bgr)
    write_odometry_calib(d / "calib.txt", CALIB)
    write_times(d / "times.txt", np.arange(n) * 0.1037)
    T_world_from_cam0 = np.stack(
        [se3_from_xyz_rpy(0, 0, 1.5 * i, 0, 0.02 * i, 0) for i in range(n)]
    )
    if poses:
        write_poses(root / "poses" / f"{seq}.txt", T_world_from_cam0)
    return scans, T_world_from_cam0


def test_frames_of_a_small_sequence(tmp_path):
    scans, T_world_from_cam0 = _write_sequence(tmp_path, image=True)
    seq = KittiOdometrySequence(tmp_path, "09")
    assert len(seq) == 3 and seq.name == "09" and seq.has_poses
    for i in range(3):
        f = seq.frame(i)
        np.testing.assert_array_equal(f.points_lidar, scans[i])
        np.testing.assert_allclose(f.T_world_from_lidar, T_world_from_cam0[i] @ T_CAM0_FROM_LIDAR)
        assert f.timestamp_s == pytest.approx(i * 0.1037)
        assert f.image.shape == (6, 8, 3) and f.image[0, 0].tolist() == [0, 0, 200]  # RGB
        np.testing.assert_array_equal(f.P2, CALIB.P2)
        assert len(f.boxes) == 0
    np.testing.assert_allclose(seq.poses(), T_world_from_cam0 @ T_CAM0_FROM_LIDAR)
    # camera 2 sits 45.38225 / 718.856 = 6.3 cm left of camera 0 (at -x in camera 0)
    T_cam2_from_cam0 = f.T_cam2_from_lidar @ np.linalg.inv(T_CAM0_FROM_LIDAR)
    np.testing.assert_allclose(T_cam2_from_cam0[:3, 3], [45.38225 / 718.856, 0, 0])
    # projecting with P2 in camera 0 equals projecting with K in camera 2
    p_lidar = np.array([12.0, 3.0, -1.0, 1.0])
    uvw0 = CALIB.P2 @ (T_CAM0_FROM_LIDAR @ p_lidar)
    uvw2 = K @ (f.T_cam2_from_lidar @ p_lidar)[:3]
    np.testing.assert_allclose(uvw0[:2] / uvw0[2], uvw2[:2] / uvw2[2])
    with pytest.raises(IndexError):
        seq.frame(3)


def test_frame_without_image(tmp_path):
    _write_sequence(tmp_path)
    f = KittiOdometrySequence(tmp_path, 9).frame(0)  # an int id is zero-padded
    assert f.image is None and f.P2 is None and f.T_cam2_from_lidar is None


def test_missing_poses_raise_only_when_asked(tmp_path):
    scans, _ = _write_sequence(tmp_path, "11", poses=False, image=True)
    seq = KittiOdometrySequence(tmp_path, "11")
    assert len(seq) == 3 and not seq.has_poses
    where = re.escape(str(tmp_path / "poses" / "11.txt"))
    with pytest.raises(DataFormatError, match=f"{where}: does not exist"):
        seq.poses()
    # frames need no pose: scans, times, images and calibration are read as usual
    for i in range(3):
        f = seq.frame(i)
        assert f.T_world_from_lidar is None
        np.testing.assert_array_equal(f.points_lidar, scans[i])
        assert f.timestamp_s == pytest.approx(i * 0.1037) and f.image.shape == (6, 8, 3)
        np.testing.assert_array_equal(f.P2, CALIB.P2)


def test_missing_sequence_lists_the_available_ones(tmp_path):
    _write_sequence(tmp_path, "00")
    _write_sequence(tmp_path, "04")
    missing = re.escape(str(tmp_path / "sequences" / "09"))
    with pytest.raises(SequenceNotFoundError, match=f"{missing}.*available: 00, 04"):
        KittiOdometrySequence(tmp_path, "09")
    with pytest.raises(SequenceNotFoundError, match="available: 00, 04"):
        open_kitti(tmp_path, "09")


def test_frame_gap_names_the_missing_scan(tmp_path):
    _write_sequence(tmp_path)
    (tmp_path / "sequences/09/velodyne/000001.bin").unlink()
    missing = re.escape(str(tmp_path / "sequences/09/velodyne/000001.bin"))
    with pytest.raises(DataFormatError, match=f"{missing}: does not exist, but frame 2 does"):
        KittiOdometrySequence(tmp_path, "09")


def test_root_that_is_a_file_or_missing(tmp_path):
    f = tmp_path / "root.txt"
    f.write_text("x")
    with pytest.raises(SequenceNotFoundError, match=f"{re.escape(str(f))}: .*is a file"):
        KittiOdometrySequence(f, "09")
    with pytest.raises(SequenceNotFoundError, match="is a file"):
        open_kitti(f, "09")
    with pytest.raises(SequenceNotFoundError, match="does not exist"):
        open_kitti(tmp_path / "nope", "09")
    with pytest.raises(SequenceNotFoundError, match="not a KITTI root"):
        open_kitti(tmp_path, "09")


def test_inconsistent_files(tmp_path):
    _write_sequence(tmp_path)
    d = tmp_path / "sequences/09"
    write_times(d / "times.txt", [0.0, 0.1])
    with pytest.raises(
        DataFormatError, match=f"{re.escape(str(d / 'times.txt'))}: has 2 lines for 3 scans"
    ):
        KittiOdometrySequence(tmp_path, "09")
    _write_sequence(tmp_path)
    write_poses(tmp_path / "poses/09.txt", np.stack([np.eye(4)] * 4))
    with pytest.raises(DataFormatError, match="has 4 poses for 3 scans"):
        KittiOdometrySequence(tmp_path, "09")
    _write_sequence(tmp_path)
    (d / "calib.txt").write_text((d / "calib.txt").read_text().replace("Tr:", "Tx:"))
    with pytest.raises(DataFormatError, match="missing key 'Tr'"):
        KittiOdometrySequence(tmp_path, "09")
    _write_sequence(tmp_path)
    (d / "velodyne/scan.bin").write_bytes(b"")
    with pytest.raises(DataFormatError, match="not a frame number"):
        KittiOdometrySequence(tmp_path, "09")


def test_open_kitti_detects_odometry(tmp_path):
    _write_sequence(tmp_path)
    seq = open_kitti(tmp_path, "09")
    assert isinstance(seq, KittiOdometrySequence) and len(seq) == 3


def test_real_scans_and_poses_in_odometry_layout(shared_kitti, tmp_path):
    """The five real scans, with the first poses of sequence 04, as the app would see them."""
    from flowcore.kitti.formats import read_poses

    raw = sorted((shared_kitti / "raw_scans/velodyne_points/data").glob("*.bin"))
    d = tmp_path / "sequences/04"
    for i, src in enumerate(raw):
        write_velodyne_bin(d / "velodyne" / f"{i:06d}.bin", read_velodyne_bin(src))
    write_odometry_calib(d / "calib.txt", CALIB)
    T_world_from_cam0 = read_poses(shared_kitti / "poses/04.txt")[: len(raw)]
    write_poses(tmp_path / "poses/04.txt", T_world_from_cam0)
    seq = open_kitti(tmp_path, "04")
    f = seq.frame(4)
    assert 120_000 < len(f.points_lidar) < 125_000
    np.testing.assert_allclose(f.T_world_from_lidar, T_world_from_cam0[4] @ T_CAM0_FROM_LIDAR)
    assert f.timestamp_s == pytest.approx(0.4)


def test_pykitti_reads_what_the_writers_wrote(tmp_path):
    pykitti = pytest.importorskip("pykitti")
    scans, T_world_from_cam0 = _write_sequence(tmp_path, n=4, image=True)
    ours = KittiOdometrySequence(tmp_path, "09")
    theirs = pykitti.odometry(str(tmp_path), "09")
    assert len(theirs) == len(ours) == 4
    np.testing.assert_allclose(np.stack(theirs.poses), T_world_from_cam0)
    np.testing.assert_allclose(theirs.calib.T_cam0_velo, T_CAM0_FROM_LIDAR)
    np.testing.assert_allclose(theirs.calib.T_cam2_velo, ours.frame(0).T_cam2_from_lidar)
    np.testing.assert_allclose(theirs.calib.P_rect_20, CALIB.P2)
    for i in range(4):
        np.testing.assert_array_equal(theirs.get_velo(i), ours.frame(i).points_lidar)
        np.testing.assert_array_equal(np.asarray(theirs.get_cam2(i)), ours.frame(i).image)
    assert [t.total_seconds() for t in theirs.timestamps] == pytest.approx(ours.times_s.tolist())
