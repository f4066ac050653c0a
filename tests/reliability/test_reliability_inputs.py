"""The bad-input catalogue of issue 8 (docs/reliability.md), one test per item, in-process.

Every bad file gives a :mod:`flowcore.errors` exception whose message starts with the path
and says what is wrong. Items already covered elsewhere are named in the doc (tests/kitti,
tests/train) and only their missing variants are here. The CLI side (exit 2, one line, no
traceback) is tests/reliability/test_reliability_cli.py.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from relfixtures import (
    IMAGE_WH,
    LABEL_LINE,
    can_deny_reads,
    pose_line,
    write_odometry,
    write_png,
    write_tracking,
)

from flowcore.errors import (
    DataFormatError,
    FlowvizError,
    SequenceNotFoundError,
    UnreadableFileError,
)
from flowcore.grid import GridSpec, compute_grid
from flowcore.kitti import (
    KittiOdometrySequence,
    KittiTrackingSequence,
    image_size,
    open_kitti,
    read_image,
    read_image_sequence,
    sequence_images,
)
from flowcore.kitti.formats import (
    read_odometry_calib,
    read_poses,
    read_poses_indexed,
    read_tracking_calib,
    read_tracking_labels,
    read_velodyne_bin,
)
from flowcore.kitti.velodyne import MAX_SCAN_POINTS
from flowcore.train.checkpoint import CheckpointError, load_checkpoint


def raises_at(path: Path, match: str, *, line: int | None = None, exc=DataFormatError):
    """The error names ``path`` (and ``line``) first, then the problem."""
    where = re.escape(f"{path}:{line}:" if line is not None else f"{path}:")
    return pytest.raises(exc, match=f"^{where} .*{match}")


# ====================================================================== S: Velodyne scans


@pytest.mark.parametrize("size", [1, 15, 17, 100, 16 * 1000 + 8])
def test_S1_odd_sized_scan(tmp_path, size):
    p = tmp_path / "000000.bin"
    p.write_bytes(np.random.default_rng(size).bytes(size))
    with raises_at(p, f"size {size} bytes is not a multiple of 16"):
        read_velodyne_bin(p)


def test_S1_truncated_at_a_point_boundary_loads_the_points_that_are_there(tmp_path):
    # undetectable in a format without a header: documented, not refused
    p = tmp_path / "000000.bin"
    pts = np.random.default_rng(0).normal(size=(10, 4)).astype(np.float32)
    p.write_bytes(pts.tobytes()[: 16 * 7])
    np.testing.assert_array_equal(read_velodyne_bin(p), pts[:7])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_S2_non_finite_point_is_named(tmp_path, bad):
    p = tmp_path / "000000.bin"
    pts = np.ones((6, 4), np.float32)
    pts[4, 2] = bad
    pts.tofile(p)
    with raises_at(p, r"point 4 is not finite: \[1.0, 1.0, -?(nan|inf), 1.0\]"):
        read_velodyne_bin(p)


def test_S3_empty_scan_is_valid_end_to_end(tmp_path):
    """Decision: an empty scan (0 bytes) is a scan with no returns: an all-zero, unobserved
    grid, and a pair result with finite flows and losses."""
    from flowcore.model import ModelConfig
    from flowcore.pipeline import FlowPipeline

    d = write_odometry(tmp_path, n=2)
    (d / "velodyne/000000.bin").write_bytes(b"")
    (d / "velodyne/000001.bin").write_bytes(b"")
    seq = KittiOdometrySequence(tmp_path, "09")
    f0, f1 = seq.frame(0), seq.frame(1)
    assert f0.points_lidar.shape == (0, 4)
    grid = compute_grid(f0.points_lidar)
    assert not grid.layers.any() and not grid.observed.any()
    spec = GridSpec(extent_m=9.6, cell_m=0.15)
    pipe = FlowPipeline.untrained(ModelConfig(width_mult=0.25), spec=spec, seed=0)
    r = pipe.run(f0, f1)
    assert np.isfinite(r.flow_fw).all() and all(np.isfinite(v) for v in r.losses.values())


def test_S4_a_scan_beyond_the_point_limit_is_refused_before_reading(tmp_path):
    p = tmp_path / "huge.bin"
    with open(p, "wb") as f:  # sparse: no disk, no memory
        f.truncate(16 * (MAX_SCAN_POINTS + 1))
    with raises_at(p, f"holds {MAX_SCAN_POINTS + 1:,} points, more than the limit"):
        read_velodyne_bin(p)


def test_S5_a_fifo_or_folder_where_a_scan_is_expected_does_not_block(tmp_path):
    fifo = tmp_path / "000000.bin"
    os.mkfifo(fifo)  # reading a FIFO with no writer would block forever
    with raises_at(fifo, "is not a regular file"):
        read_velodyne_bin(fifo)
    folder = tmp_path / "000001.bin"
    folder.mkdir()
    with raises_at(folder, r"is not a regular file \(it is a folder\)"):
        read_velodyne_bin(folder)


# ====================================================================== P: poses


@pytest.mark.parametrize("count", [11, 13, 24])
def test_P1_line_with_missing_or_extra_numbers(tmp_path, count):
    p = tmp_path / "09.txt"
    p.write_text(pose_line(np.eye(4)) + "\n" + " ".join(["0"] * count) + "\n")
    with raises_at(p, f"expected 12 numbers like the first line, got {count}", line=2):
        read_poses_indexed(p)
    with raises_at(p, f"got {count}", line=2):
        read_poses(p)


def test_P1_first_line_with_extra_numbers(tmp_path):
    p = tmp_path / "09.txt"
    p.write_text(pose_line(np.eye(4)) + " 7\n")
    with raises_at(p, r"expected 12 numbers \(row-major 3x4\), got 13", line=1):
        read_poses(p)


@pytest.mark.parametrize(
    ("R", "message"),
    [
        (np.diag([2.0, 1.0, 1.0]), r"not orthonormal: max \|R\^T R - I\| = 3 > 0.001"),
        (np.array([[1.0, 0.2, 0], [0, 1, 0], [0, 0, 1]]), "not orthonormal"),  # sheared
        (np.diag([1.0, 1.0, -1.0]), "a reflection: det R = -1"),
        # orthonormal within 1e-3 but det R = 1.00135: caught by the determinant
        (np.eye(3) * 1.00045, r"not rigid: det R = 1.00135, expected 1 within 0.001"),
    ],
)
def test_P2_rotation_that_is_not_rigid(tmp_path, R, message):
    p = tmp_path / "09.txt"
    T = np.eye(4)
    T[:3, :3] = R
    p.write_text(pose_line(np.eye(4)) + "\n" + pose_line(T) + "\n")
    with raises_at(p, message, line=2):
        read_poses(p)


def test_P2_kitti_precision_rotations_pass(tmp_path):
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [0.1, -0.4, 2.0]).as_matrix()
    p = tmp_path / "09.txt"
    T = np.eye(4)
    T[:3, :3] = np.round(R, 6)  # 7 significant digits, as KITTI writes them
    p.write_text(pose_line(T) + "\n")
    assert read_poses(p).shape == (1, 4, 4)


def test_P3_pose_count_must_match_the_scans(tmp_path):
    write_odometry(tmp_path, n=3)
    p = tmp_path / "poses/09.txt"
    p.write_text(p.read_text() + pose_line(np.eye(4)) + "\n")
    with raises_at(p, "has 4 poses for 3 scans"):
        KittiOdometrySequence(tmp_path, "09")


# ====================================================================== L: label_02


@pytest.mark.parametrize("count", [1, 16, 19])
def test_L1_label_line_with_a_wrong_field_count(tmp_path, count):
    p = tmp_path / "0000.txt"
    fields = (LABEL_LINE.format(f=0) + " 0.9 7").split()
    p.write_text(LABEL_LINE.format(f=0) + "\n" + " ".join(fields[:count]) + "\n")
    with raises_at(p, rf"expected 17 fields \(18 with a score\), got {count}", line=2):
        read_tracking_labels(p)


@pytest.mark.parametrize("cls", ["Bus", "car", "DontCare2"])
def test_L2_unknown_class(tmp_path, cls):
    p = tmp_path / "0000.txt"
    p.write_text(LABEL_LINE.format(f=0).replace("Car", cls) + "\n")
    with raises_at(p, f"unknown class '{cls}' \\(KITTI classes: Car, Van", line=1):
        read_tracking_labels(p)


def test_L_bad_labels_stop_the_tracking_sequence(tmp_path):
    base = write_tracking(tmp_path)
    label = base / "label_02/0000.txt"
    label.write_text(label.read_text().replace("Car", "Spaceship", 1))
    with raises_at(label, "unknown class 'Spaceship'", line=1):
        open_kitti(tmp_path, "0000")


# ====================================================================== C: calib


@pytest.mark.parametrize("key", ["P0", "P2", "Tr"])
def test_C1_odometry_calib_missing_a_key(tmp_path, key):
    d = write_odometry(tmp_path)
    calib = d / "calib.txt"
    kept = [ln for ln in calib.read_text().splitlines() if not ln.startswith(f"{key}:")]
    calib.write_text("\n".join(kept) + "\n")
    with raises_at(calib, f"missing key '{key}' \\(found: "):
        KittiOdometrySequence(tmp_path, "09")


@pytest.mark.parametrize(
    ("drop", "key"),
    [("R_rect", "R_rect"), ("Tr_velo_cam", "Tr_velo_cam"), ("Tr_imu_velo", "Tr_imu_velo")],
)
def test_C1_tracking_calib_missing_a_key(tmp_path, drop, key):
    base = write_tracking(tmp_path)
    calib = base / "calib/0000.txt"
    kept = [ln for ln in calib.read_text().splitlines() if not ln.startswith(drop)]
    calib.write_text("\n".join(kept) + "\n")
    with raises_at(calib, f"missing key '{key}'"):
        KittiTrackingSequence(tmp_path, "0000")


def test_C2_calib_key_with_wrong_count_or_non_rigid_transform(tmp_path):
    d = write_odometry(tmp_path)
    calib = d / "calib.txt"
    text = calib.read_text()
    tr = next(ln for ln in text.splitlines() if ln.startswith("Tr:"))
    calib.write_text(text.replace(tr, "Tr: 1 0 0 0 0 1 0 0 0 0 1"))
    with raises_at(calib, "key 'Tr' has 11 numbers, expected 12"):
        read_odometry_calib(calib)
    calib.write_text(text.replace(tr, "Tr: 2 0 0 0 0 1 0 0 0 0 1 0"))
    with raises_at(calib, "key 'Tr': rotation is not orthonormal"):
        read_odometry_calib(calib)
    base = write_tracking(tmp_path / "t")
    tcalib = base / "calib/0000.txt"
    text = tcalib.read_text()
    r_rect = next(ln for ln in text.splitlines() if ln.startswith("R_rect"))
    tcalib.write_text(text.replace(r_rect, "R_rect 1 0 0 0 1 0 0 0 -1"))
    with raises_at(tcalib, "key 'R_rect': rotation is a reflection"):
        read_tracking_calib(tcalib)


# ====================================================================== I: camera images


def test_I0_a_consistent_sequence_reads(tmp_path):
    write_odometry(tmp_path, n=3, images=True)
    seq = KittiOdometrySequence(tmp_path, "09")
    images = sequence_images(seq)
    assert len(images) == 3 and images.size_wh == IMAGE_WH
    rgb = images.read(2)
    assert (
        rgb.shape == (376, 1241, 3)
        and rgb.dtype == np.uint8
        and rgb[0, 0].tolist() == [40, 90, 200]
    )
    np.testing.assert_array_equal(seq.frame(2).image, rgb)  # OpenCV and PIL agree
    write_tracking(tmp_path / "t", n=2, images=True)
    assert sequence_images(open_kitti(tmp_path / "t", "0000")).size_wh == IMAGE_WH


def test_I1_frames_of_different_sizes(tmp_path):
    d = write_odometry(tmp_path, n=3, images=True)
    odd = write_png(d / "image_2/000002.png", (1242, 375))
    with raises_at(odd, "image is 1242 x 375 px but 000000.png is 1241 x 376 px"):
        sequence_images(KittiOdometrySequence(tmp_path, "09"))


@pytest.mark.parametrize("size_wh", [(600, 376), (1241, 180), (320, 96)])
def test_I2_principal_point_outside_the_images(tmp_path, size_wh):
    d = write_odometry(tmp_path, n=2)
    for i in range(2):
        write_png(d / "image_2" / f"{i:06d}.png", size_wh)
    w, h = size_wh
    with raises_at(
        d / "calib.txt",
        rf"P2 principal point \(cx 607.2, cy 185.2\) px lies outside the {w} x {h} px images",
    ):
        sequence_images(KittiOdometrySequence(tmp_path, "09"))
    # the same check for a tracking sequence names its calib file
    base = write_tracking(tmp_path / "t", n=1)
    write_png(base / "image_02/0000/000000.png", size_wh)
    with raises_at(base / "calib/0000.txt", "principal point"):
        sequence_images(open_kitti(tmp_path / "t", "0000"))


def test_I3_missing_gapped_or_extra_images(tmp_path):
    d = write_odometry(tmp_path, n=3, images=True)
    seq = KittiOdometrySequence(tmp_path, "09")
    (d / "image_2/000001.png").unlink()
    with raises_at(d / "image_2/000001.png", "does not exist, but frame 2 does"):
        sequence_images(seq)
    (d / "image_2/000002.png").unlink()
    with raises_at(d / "image_2", "has 1 images for 3 frames"):
        sequence_images(seq)
    with raises_at(tmp_path / "nope", "does not exist or is not a folder"):
        read_image_sequence(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with raises_at(tmp_path / "empty", "holds no .png images"):
        read_image_sequence(tmp_path / "empty")


def test_I4_not_an_image_or_truncated(tmp_path):
    text = tmp_path / "000000.png"
    text.write_text("not a png")
    with raises_at(text, "is not an image PIL can read"):
        image_size(text)
    good = write_png(tmp_path / "good.png", (64, 48))
    cut = tmp_path / "cut.png"
    cut.write_bytes(good.read_bytes()[:-60])  # header intact, pixels cut
    assert image_size(cut) == (64, 48)
    with raises_at(cut, "image is truncated or corrupt"):
        read_image(cut)
    with raises_at(good, "image is 64 x 48 px, expected 1241 x 376"):
        read_image(good, expect_size_wh=IMAGE_WH)


# ====================================================================== G: frame numbering


def test_G1_gap_in_scan_numbering_names_the_missing_scan(tmp_path):
    d = write_odometry(tmp_path, n=4)
    (d / "velodyne/000002.bin").unlink()  # 000000, 000001, 000003
    with raises_at(
        d / "velodyne/000002.bin", r"does not exist, but frame 3 does \(frames must be numbered"
    ):
        KittiOdometrySequence(tmp_path, "09")
    base = write_tracking(tmp_path / "t", n=3)
    (base / "velodyne/0000/000000.bin").unlink()
    with raises_at(base / "velodyne/0000/000000.bin", "does not exist, but frame 1 does"):
        KittiTrackingSequence(tmp_path / "t", "0000")


def test_G2_scan_file_that_is_not_a_frame_number(tmp_path):
    d = write_odometry(tmp_path)
    (d / "velodyne/0000a1.bin").write_bytes(b"")
    with raises_at(d / "velodyne/0000a1.bin", "file name is not a frame number"):
        KittiOdometrySequence(tmp_path, "09")


# ====================================================================== U: unreadable files


def test_U1_a_folder_where_a_file_is_expected(tmp_path):
    """What root sees of an unreadable file, simulated for every reader: a folder there."""
    d = write_odometry(tmp_path)
    for name in ("calib.txt", "times.txt"):
        (d / name).unlink()
        (d / name).mkdir()
        with raises_at(d / name, r"is not a regular file \(it is a folder\)"):
            KittiOdometrySequence(tmp_path, "09")
        (d / name).rmdir()
        write_odometry(tmp_path)
    poses = tmp_path / "poses/09.txt"
    poses.unlink()
    poses.mkdir()
    with raises_at(poses, "is not a regular file"):
        KittiOdometrySequence(tmp_path, "09")
    poses.rmdir()
    write_odometry(tmp_path)
    scan = d / "velodyne/000001.bin"
    scan.unlink()
    scan.mkdir()
    seq = KittiOdometrySequence(tmp_path, "09")
    with raises_at(scan, "is not a regular file"):
        seq.frame(1)
    base = write_tracking(tmp_path / "t")
    (base / "label_02/0000.txt").unlink()
    (base / "label_02/0000.txt").mkdir()
    with raises_at(base / "label_02/0000.txt", "is not a regular file"):
        KittiTrackingSequence(tmp_path / "t", "0000")


def test_U2_chmod_000_files_and_folders(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root reads mode-000 files; covered by test_reliability_cli (setpriv)")
    assert can_deny_reads(tmp_path) == ()
    d = write_odometry(tmp_path, images=True)
    cases = [
        (d / "velodyne/000001.bin", lambda: read_velodyne_bin(d / "velodyne/000001.bin")),
        (tmp_path / "poses/09.txt", lambda: read_poses(tmp_path / "poses/09.txt")),
        (d / "calib.txt", lambda: KittiOdometrySequence(tmp_path, "09")),
        (d / "image_2/000000.png", lambda: sequence_images(KittiOdometrySequence(tmp_path, "09"))),
        (d / "velodyne", lambda: KittiOdometrySequence(tmp_path, "09")),
        (tmp_path / "sequences", lambda: open_kitti(tmp_path, "09")),
        (tmp_path, lambda: open_kitti(tmp_path, "09")),
    ]
    for path, call in cases:
        mode = path.stat().st_mode
        path.chmod(0)
        try:
            with pytest.raises(UnreadableFileError, match=r"cannot be read \(Permission denied\)"):
                call()
        finally:
            path.chmod(mode)


def test_U3_os_errors_inside_a_sequence_become_data_errors(tmp_path, monkeypatch):
    """An OSError from deep inside the layout code (an I/O error, a permission problem on
    a folder) reaches the caller as UnreadableFileError naming the file."""
    d = write_odometry(tmp_path)
    real_stat = Path.stat

    def stat(self, *a, **k):
        if self.name == "times.txt":
            raise PermissionError(13, "Permission denied", str(self))
        return real_stat(self, *a, **k)

    monkeypatch.setattr(Path, "stat", stat)
    with raises_at(
        d / "times.txt", r"cannot be read \(Permission denied\)", exc=UnreadableFileError
    ):
        KittiOdometrySequence(tmp_path, "09")


# ====================================================================== R: data root


def test_R1_data_root_that_is_a_file_missing_or_not_kitti(tmp_path):
    f = tmp_path / "root.txt"
    f.write_text("x")
    with pytest.raises(
        SequenceNotFoundError, match=f"^{re.escape(str(f))}: KITTI data root is a file"
    ):
        open_kitti(f, "09")
    with pytest.raises(SequenceNotFoundError, match="does not exist"):
        open_kitti(tmp_path / "nope", "09")
    with pytest.raises(SequenceNotFoundError, match="not a KITTI root"):
        open_kitti(tmp_path, "09")


# ====================================================================== K: checkpoints
# truncated, a foreign torch.save'd dict, another configuration and NaN weights are
# tests/train/test_train_loop.py::test_checkpoint_refusals; the variants it lacks:


@pytest.mark.parametrize(
    "content",
    [
        b"model weights, honestly\n",
        b"",
        bytes(np.random.default_rng(0).integers(0, 256, 4096, np.uint8)),
    ],
    ids=["text", "empty", "random-bytes"],
)
def test_K1_text_empty_or_random_file_as_checkpoint(tmp_path, content):
    p = tmp_path / "model.pt"
    p.write_bytes(content)
    with pytest.raises(CheckpointError, match=f"^{re.escape(str(p))}: not a readable checkpoint"):
        load_checkpoint(p)


def test_K2_foreign_objects_that_unpickle(tmp_path):
    for name, obj in {"list.pt": [1, 2, 3], "tensor.pt": torch.zeros(3)}.items():
        torch.save(obj, tmp_path / name)
        with pytest.raises(CheckpointError, match="not a flowviz checkpoint"):
            load_checkpoint(tmp_path / name)


def test_every_catalogue_error_is_a_flowviz_error():
    # the CLI maps exactly these to exit 2 and the app to 422
    for exc in (DataFormatError, UnreadableFileError, SequenceNotFoundError, CheckpointError):
        assert issubclass(exc, FlowvizError)
