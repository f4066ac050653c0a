"""KITTI raw drives (``DATE/DATE_drive_NNNN_sync``): drives written with the project's raw
writer, read back by :class:`KittiRawSequence` and by pykitti's raw loader; KITTI's own
calibration text; the real raw scans of the shared data (skipped when absent)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from flowcore.conventions import invert_se3, se3_from_xyz_rpy
from flowcore.errors import DataFormatError, SequenceNotFoundError
from flowcore.frame import Frame, Sequence
from flowcore.kitti import KittiRawSequence, KittiTrackingSequence, open_kitti
from flowcore.kitti.calib import TrackingCalib, read_tracking_calib
from flowcore.kitti.oxts import oxts_to_poses, poses_to_oxts, read_oxts
from flowcore.kitti.raw import (
    read_raw_calib,
    read_raw_timestamps,
    write_raw_calib,
    write_raw_drive,
    write_raw_drive_of,
)
from flowcore.sources import open_sequence

DRIVE = "2011_09_26_drive_0001_sync"
K = np.array([[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])


def _P(tx_px: float) -> np.ndarray:
    return np.column_stack([K, [tx_px, 0, 0]])


R_RECT = se3_from_xyz_rpy(0, 0, 0, 0.0005, -0.0017, 0.0098)[:3, :3]  # about 2011_09_26's
CALIB = TrackingCalib(
    _P(0),
    _P(-387.5744),
    _P(44.85728),
    _P(-337.2877),
    R_rect=R_RECT,
    T_cam_from_velo=np.array(
        [[0.0, -1, 0, -0.004], [0, 0, -1, -0.076], [1, 0, 0, -0.272], [0, 0, 0, 1]]
    ),
    T_velo_from_imu=se3_from_xyz_rpy(-0.8087, 0.3196, -0.7997, 0.001, -0.002, 0.003),
)


class Drive(Sequence):
    """n frames of random scans along a gently turning, climbing path (lidar poses)."""

    def __init__(self, n: int = 4):
        self.name = "drive"
        self.calib = CALIB
        rng = np.random.default_rng(3)
        self._scans = [rng.normal(scale=8, size=(80 + i, 4)).astype(np.float32) for i in range(n)]

    def __len__(self) -> int:
        return len(self._scans)

    def pose(self, i: int) -> np.ndarray:
        return se3_from_xyz_rpy(1.1 * i, 0.2 * i, 0.05 * i, 0.003 * i, -0.002 * i, 0.03 * i)

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        return Frame(i, self._scans[i], self.pose(i), timestamp_s=5.0 + 0.1037 * i)


def test_oxts_round_trip():
    P = np.stack(
        [se3_from_xyz_rpy(3.0 * i, -i, 0.2 * i, 0.01 * i, 0.02, 0.4 * i) for i in range(5)]
    )
    back = oxts_to_poses(poses_to_oxts(P))
    np.testing.assert_allclose(back, invert_se3(P[0]) @ P, atol=1e-6)


def test_a_written_drive_reads_back(tmp_path):
    src = Drive()
    d = write_raw_drive_of(src, tmp_path, DRIVE)
    assert d == tmp_path / "2011_09_26" / DRIVE
    assert (d / "velodyne_points/data/0000000003.bin").is_file()
    assert (d / "oxts/data/0000000003.txt").is_file()
    seq = open_kitti(tmp_path, DRIVE)
    assert isinstance(seq, KittiRawSequence) and len(seq) == 4 and seq.name == DRIVE
    # poses: the source's lidar poses, re-expressed with frame 0's lidar as the world
    expected = invert_se3(src.pose(0)) @ np.stack([src.pose(i) for i in range(4)])
    np.testing.assert_allclose(seq.poses(), expected, atol=1e-6)
    for i in range(4):
        f = seq.frame(i)
        np.testing.assert_array_equal(f.points_lidar, src.frame(i).points_lidar)
        np.testing.assert_allclose(f.T_world_from_lidar, expected[i], atol=1e-6)
        assert f.timestamp_s == pytest.approx(0.1037 * i, abs=1e-6)
        assert f.image is None and f.P2 is None and len(f.boxes) == 0
    for name in ("P0", "P1", "P2", "P3", "R_rect", "T_cam_from_velo", "T_velo_from_imu"):
        np.testing.assert_allclose(getattr(seq.calib, name), getattr(CALIB, name))
    # the twin-style path through the command line's opener too
    assert isinstance(open_sequence(DRIVE, tmp_path), KittiRawSequence)
    # and with the DATE folder itself as the root
    assert len(open_kitti(tmp_path / "2011_09_26", DRIVE)) == 4


def test_a_drive_with_camera_images(tmp_path):
    import cv2

    d = write_raw_drive_of(Drive(2), tmp_path, DRIVE)
    (d / "image_02/data").mkdir(parents=True)
    bgr = np.zeros((5, 7, 3), np.uint8)
    bgr[..., 2] = 255  # red in OpenCV's order
    cv2.imwrite(str(d / "image_02/data/0000000001.png"), bgr)
    seq = KittiRawSequence(tmp_path, DRIVE)
    assert seq.frame(0).image is None and seq.frame(0).P2 is None
    f = seq.frame(1)
    assert f.image.shape == (5, 7, 3) and f.image[0, 0].tolist() == [255, 0, 0]  # RGB
    np.testing.assert_array_equal(f.P2, CALIB.P2)
    np.testing.assert_allclose(f.T_cam2_from_lidar, CALIB.T_cam2_from_lidar)


def test_pykitti_reads_the_same_drive(tmp_path):
    pykitti = pytest.importorskip("pykitti")
    write_raw_drive_of(Drive(), tmp_path, DRIVE)
    theirs = pykitti.raw(str(tmp_path), "2011_09_26", "0001")
    ours = KittiRawSequence(tmp_path, DRIVE)
    assert len(theirs) == len(ours) == 4
    np.testing.assert_allclose(theirs.calib.T_velo_imu, CALIB.T_velo_from_imu, atol=1e-12)
    np.testing.assert_allclose(theirs.calib.T_cam2_velo, ours.calib.T_cam2_from_lidar, atol=1e-9)
    T_w_lidar = np.stack([o.T_w_imu @ np.linalg.inv(theirs.calib.T_velo_imu) for o in theirs.oxts])
    np.testing.assert_allclose(
        invert_se3(T_w_lidar[0]) @ T_w_lidar, ours.poses(), atol=1e-6
    )  # pykitti's world keeps the first rotation; relative to frame 0 they agree
    np.testing.assert_array_equal(theirs.get_velo(2), ours.frame(2).points_lidar)


KITTI_CAM_TO_CAM = """calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
K_00: 9.842439e+02 0.000000e+00 6.900000e+02 0.000000e+00 9.808141e+02 2.331966e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_00: -3.728755e-01 2.037299e-01 2.219027e-03 1.383707e-03 -7.233722e-02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P_rect_01: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""
KITTI_VELO_TO_CAM = """calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
delta_f: 0.000000e+00 0.000000e+00
delta_c: 0.000000e+00 0.000000e+00
"""
KITTI_IMU_TO_VELO = """calib_time: 25-May-2012 16:47:16
R: 9.999976e-01 7.553071e-04 -2.035826e-03 -7.854027e-04 9.998898e-01 -1.482298e-02 2.024406e-03 1.482454e-02 9.998881e-01
T: -8.086759e-01 3.195559e-01 -7.997231e-01
"""


def _write_kitti_calib_text(date_dir: Path) -> None:
    date_dir.mkdir(parents=True, exist_ok=True)
    (date_dir / "calib_cam_to_cam.txt").write_text(KITTI_CAM_TO_CAM)
    (date_dir / "calib_velo_to_cam.txt").write_text(KITTI_VELO_TO_CAM)
    (date_dir / "calib_imu_to_velo.txt").write_text(KITTI_IMU_TO_VELO)


def test_kittis_own_calibration_text(tmp_path):
    """The files as KITTI ships them: a calib_time text line, keys the reader does not use."""
    _write_kitti_calib_text(tmp_path)
    c = read_raw_calib(tmp_path)
    assert c.P2[0, 3] == pytest.approx(44.85728) and c.P2[2, 3] == pytest.approx(2.745884e-03)
    assert c.T_velo_from_imu[:3, 3] == pytest.approx([-0.8086759, 0.3195559, -0.7997231])
    assert c.T_cam_from_velo[2, 0] == pytest.approx(0.9998621)
    assert c.R_rect[0, 1] == pytest.approx(9.837760e-03)
    # our writer's files read back the same
    write_raw_calib(tmp_path / "again", c)
    again = read_raw_calib(tmp_path / "again")
    for name in ("P2", "R_rect", "T_cam_from_velo", "T_velo_from_imu"):
        np.testing.assert_allclose(getattr(again, name), getattr(c, name))


def test_timestamps_are_seconds_from_the_first(tmp_path):
    p = tmp_path / "timestamps.txt"
    p.write_text(
        "2011-09-26 23:59:59.950000000\n2011-09-27 00:00:00.053705000\n"
        "2011-09-27 00:00:00.157000000\n"
    )
    np.testing.assert_allclose(read_raw_timestamps(p), [0.0, 0.103705, 0.207], atol=1e-9)
    p.write_text("2011-09-26 13:02:25.9\n2011-09-26 13:02:25.8\n")
    with pytest.raises(DataFormatError, match=":2: time is before"):
        read_raw_timestamps(p)
    p.write_text("13:02:25.9\n")
    with pytest.raises(DataFormatError, match=":1: expected 'YYYY-MM-DD"):
        read_raw_timestamps(p)


def test_bad_drives_name_the_file(tmp_path):
    d = write_raw_drive_of(Drive(3), tmp_path, DRIVE)
    with pytest.raises(SequenceNotFoundError, match=f"available: {DRIVE}"):
        open_kitti(tmp_path, "2011_09_26_drive_0002_sync")
    with pytest.raises(SequenceNotFoundError, match="invalid KITTI sequence id"):
        open_sequence("2011_09_26_drive_2_sync", tmp_path)
    (d / "oxts/data/0000000002.txt").unlink()
    with pytest.raises(DataFormatError, match=re.escape(f"{d / 'oxts/data'}: has 2 files for 3")):
        open_kitti(tmp_path, DRIVE)
    write_raw_drive_of(Drive(3), tmp_path, DRIVE)
    (tmp_path / "2011_09_26/calib_imu_to_velo.txt").unlink()
    where = re.escape(str(tmp_path / "2011_09_26/calib_imu_to_velo.txt"))
    with pytest.raises(DataFormatError, match=f"{where}: does not exist"):
        open_kitti(tmp_path, DRIVE)
    write_raw_drive_of(Drive(3), tmp_path, DRIVE)
    (d / "oxts/data/0000000001.txt").write_text("49.0 8.4 112.0\n")
    with pytest.raises(DataFormatError, match="0000000001.txt:1: expected 30 numbers, got 3"):
        open_kitti(tmp_path, DRIVE)
    shutil.rmtree(d / "velodyne_points")
    where = re.escape(str(d / "velodyne_points/data"))
    with pytest.raises(DataFormatError, match=f"{where}: does not exist"):
        open_kitti(tmp_path / "2011_09_26", DRIVE)  # the DATE folder as the root


def _real_raw_drive(shared_kitti: Path, root: Path) -> tuple[Path, list[Path]]:
    """The five real raw scans (copied into tmp) as a drive, with tracking 0000's first
    five GPS/IMU lines and its calibration (the scans came without either)."""
    scans = sorted((shared_kitti / "raw_scans/velodyne_points/data").glob("*.bin"))
    if len(scans) < 2:
        pytest.skip("the shared data has no raw scans")
    trk = shared_kitti / "tracking/training"
    oxts = read_oxts(trk / "oxts/0000.txt")[: len(scans)]
    calib = read_tracking_calib(trk / "calib/0000.txt")
    d = write_raw_drive(root, DRIVE, [np.zeros((0, 4), np.float32)] * len(scans), oxts, calib)
    for i, s in enumerate(scans):
        shutil.copyfile(s, d / "velodyne_points/data" / f"{i:010d}.bin")
    return d, scans


def test_the_real_raw_scans_as_a_drive(shared_kitti, tmp_path):
    _, scans = _real_raw_drive(shared_kitti, tmp_path)
    seq = open_kitti(tmp_path, DRIVE)
    assert len(seq) == len(scans)
    f = seq.frame(1)
    assert 100_000 < len(f.points_lidar) < 150_000  # an HDL-64E scan
    np.testing.assert_array_equal(f.points_lidar, np.fromfile(scans[1], dtype="<f4").reshape(-1, 4))
    trk = KittiTrackingSequence(shared_kitti / "tracking", "0000")
    np.testing.assert_allclose(seq.poses(), trk.poses()[: len(scans)], atol=1e-9)
