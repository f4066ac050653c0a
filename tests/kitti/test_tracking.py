"""KittiTrackingSequence on the real labels/calib/oxts and on small written sequences."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from flowcore.conventions import invert_se3
from flowcore.errors import DataFormatError, SequenceNotFoundError
from flowcore.kitti import KittiTrackingSequence, open_kitti
from flowcore.kitti.formats import (
    boxes_to_labels,
    oxts_to_poses,
    read_oxts,
    read_tracking_calib,
    read_tracking_labels,
    write_tracking_calib,
    write_tracking_labels,
    write_velodyne_bin,
)

TRACKING_FRAMES = [154, 447, 233, 144, 314, 297, 270, 800, 390, 803, 294,
                   373, 78, 340, 106, 376, 209, 145, 339, 1059, 837]  # fmt: skip


def test_real_sequences_open_label_and_pose_only(shared_kitti):
    root = shared_kitti / "tracking"
    for seq_id, n in zip(("0000", "0012", "0014"), (154, 78, 106), strict=True):
        seq = open_kitti(root, seq_id, require_scans=False)
        assert isinstance(seq, KittiTrackingSequence) and len(seq) == n and not seq.has_scans
        poses = seq.poses()
        assert poses.shape == (n, 4, 4)
        np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    missing = re.escape(str(root / "training/velodyne/0014/000003.bin"))
    with pytest.raises(DataFormatError, match=f"{missing}: does not exist"):
        seq.frame(3)


def test_a_sequence_without_scans_is_refused_when_opened(shared_kitti):
    """flowviz serve / eval / extract open through open_kitti: no scans, one clear line."""
    root = shared_kitti / "tracking"
    where = re.escape(str(root / "training/velodyne/0000"))
    with pytest.raises(DataFormatError, match=f"^{where}: does not exist: .*no Velodyne scans"):
        open_kitti(root, "0000")


def test_all_real_sequence_lengths(shared_kitti):
    root = shared_kitti / "tracking"
    assert [len(KittiTrackingSequence(root, f"{i:04d}")) for i in range(21)] == TRACKING_FRAMES


def test_real_poses_are_the_lidar_motion(shared_kitti):
    root = shared_kitti / "tracking"
    seq = KittiTrackingSequence(root, "0000")
    poses = seq.poses()
    T_world_from_imu = oxts_to_poses(read_oxts(root / "training/oxts/0000.txt"))
    T_velo_from_imu = seq.calib.T_velo_from_imu
    # the IMU motion moved into the lidar (to 1e-6: 7-digit calib rotations are not exactly rigid)
    for i in (1, 50, 153):
        np.testing.assert_allclose(
            poses[i], T_velo_from_imu @ T_world_from_imu[i] @ invert_se3(T_velo_from_imu), atol=1e-6
        )
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert 30 < steps.sum() < 200
    # driving forward: the lidar's own x axis, on flat ground
    assert poses[10, 0, 3] > 3 * abs(poses[10, 1, 3]) and abs(poses[10, 2, 3]) < 0.5


def test_real_boxes_per_frame(shared_kitti):
    seq = KittiTrackingSequence(shared_kitti / "tracking", "0000")
    labels = read_tracking_labels(shared_kitti / "tracking/training/label_02/0000.txt")
    b = seq.boxes(0)
    assert b.cls.tolist() == ["Van", "Cyclist", "Pedestrian"]  # the two DontCare dropped
    assert b.track_id.tolist() == [0, 1, 2]
    total = sum(len(seq.boxes(i)) for i in range(len(seq)))
    assert total == int((labels.type != "DontCare").sum())
    with pytest.raises(IndexError):
        seq.boxes(154)


def test_missing_tracking_sequence_lists_available(shared_kitti):
    with pytest.raises(
        SequenceNotFoundError, match=r"oxts/0042.txt.*available: 0000, 0001, .*0020"
    ):
        KittiTrackingSequence(shared_kitti / "tracking", "0042")
    with pytest.raises(SequenceNotFoundError, match="available: 0000"):
        open_kitti(shared_kitti / "tracking", "42")


def _write_tracking(shared_kitti: Path, root: Path, *, n: int = 3, scans: bool = True):
    """Sequence 0000's calib and first n oxts lines, boxes of its labels, random scans."""
    src = shared_kitti / "tracking/training"
    base = root / "training"
    calib = read_tracking_calib(src / "calib/0000.txt")
    write_tracking_calib(base / "calib/0000.txt", calib)
    (base / "oxts").mkdir(parents=True)
    lines = (src / "oxts/0000.txt").read_text().splitlines()[:n]
    (base / "oxts/0000.txt").write_text("\n".join(lines) + "\n")
    labels = read_tracking_labels(src / "label_02/0000.txt")
    labels = labels.select(labels.frame < n)
    write_tracking_labels(base / "label_02/0000.txt", labels)
    rng = np.random.default_rng(0)
    points = [rng.normal(size=(30, 4)).astype(np.float32) for _ in range(n)]
    if scans:
        for i, pts in enumerate(points):
            write_velodyne_bin(base / f"velodyne/0000/{i:06d}.bin", pts)
    return calib, labels, points


def test_frames_of_a_written_sequence(shared_kitti, tmp_path):
    calib, labels, points = _write_tracking(shared_kitti, tmp_path)
    img_dir = tmp_path / "training/image_02/0000"
    img_dir.mkdir(parents=True)
    cv2.imwrite(str(img_dir / "000001.png"), np.full((4, 5, 3), (0, 0, 255), np.uint8))
    seq = open_kitti(tmp_path, "0000")
    assert isinstance(seq, KittiTrackingSequence) and len(seq) == 3 and seq.has_scans
    for i in range(3):
        f = seq.frame(i)
        np.testing.assert_array_equal(f.points_lidar, points[i])
        np.testing.assert_array_equal(f.T_world_from_lidar, seq.poses()[i])
        assert f.timestamp_s == pytest.approx(0.1 * i)
        assert f.boxes.track_id.tolist() == seq.boxes(i).track_id.tolist()
    assert seq.frame(0).image is None and seq.frame(0).P2 is None
    f1 = seq.frame(1)
    assert f1.image[0, 0].tolist() == [255, 0, 0]  # red, in RGB order
    np.testing.assert_array_equal(f1.P2, calib.P2)
    # a labelled box centre projects to the centre of its 2D box region through K and cam2
    box = f1.boxes.select(np.array([0]))
    lab = boxes_to_labels(1, box, calib.T_rectcam_from_velo, calib.P2, (1242, 375))
    uvw = calib.P2[:, :3] @ (f1.T_cam2_from_lidar @ np.append(box.centre_lidar[0], 1))[:3]
    u, v = uvw[:2] / uvw[2]
    left, top, right, bottom = lab.bbox[0]
    assert left < u < right and top < v < bottom


def test_scan_count_and_label_frames_must_match_oxts(shared_kitti, tmp_path):
    _write_tracking(shared_kitti, tmp_path)
    scan_dir = tmp_path / "training/velodyne/0000"
    (scan_dir / "000002.bin").unlink()
    with pytest.raises(
        DataFormatError, match=f"{re.escape(str(scan_dir))}: has 2 scans but .* has 3 frames"
    ):
        KittiTrackingSequence(tmp_path, "0000")
    (scan_dir / "000001.bin").rename(scan_dir / "000002.bin")
    with pytest.raises(DataFormatError, match="000001.bin: does not exist"):
        KittiTrackingSequence(tmp_path, "0000")
    shutil.rmtree(scan_dir)
    oxts = tmp_path / "training/oxts/0000.txt"
    oxts.write_text(oxts.read_text().splitlines()[0] + "\n")
    with pytest.raises(
        DataFormatError, match="label_02/0000.txt: labels frame 2 but .* has 1 frames"
    ):
        KittiTrackingSequence(tmp_path, "0000")


def test_missing_calib_or_bad_label(shared_kitti, tmp_path):
    _write_tracking(shared_kitti, tmp_path, scans=False)
    label = tmp_path / "training/label_02/0000.txt"
    lines = label.read_text().splitlines()
    label.write_text("\n".join(lines[:2] + [" ".join(lines[2].split()[:16])]) + "\n")
    with pytest.raises(DataFormatError, match=f"{re.escape(str(label))}:3: expected 17 fields"):
        KittiTrackingSequence(tmp_path, "0000")
    label.unlink()  # labels are optional (the testing split has none)
    seq = KittiTrackingSequence(tmp_path, "0000")
    assert len(seq.boxes(0)) == 0
    calib = tmp_path / "training/calib/0000.txt"
    calib.write_text("\n".join(l for l in calib.read_text().splitlines() if not l.startswith("P2")))  # noqa: E741
    with pytest.raises(DataFormatError, match="missing key 'P2'"):
        KittiTrackingSequence(tmp_path, "0000")
    calib.unlink()
    with pytest.raises(DataFormatError, match="calib/0000.txt: does not exist"):
        KittiTrackingSequence(tmp_path, "0000")
