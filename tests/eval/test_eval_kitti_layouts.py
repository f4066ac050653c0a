"""``flowviz eval`` on the KITTI layouts a user has: an odometry folder without poses
(sequences 11-21, a user's own drive), a raw drive, and a tracking sequence without scans
(refused when opened, by eval, extract and serve alike). The folders are written here with
the project's writers; the real tracking root of the shared data is used where present."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from flowcore.cli import main
from flowcore.conventions import invert_se3, se3_from_xyz_rpy, transform_points
from flowcore.eval.rows import agreement_metrics, no_poses_note, trajectory_metrics
from flowcore.frame import Frame, Sequence
from flowcore.kitti.calib import OdometryCalib, TrackingCalib, write_tracking_calib
from flowcore.kitti.formats import write_odometry_calib, write_times, write_velodyne_bin
from flowcore.kitti.raw import write_raw_drive_of

K = np.array([[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
T_CAM0_FROM_LIDAR = np.array(
    [[0.0, -1, 0, -0.004], [0, 0, -1, -0.076], [1, 0, 0, -0.272], [0, 0, 0, 1]]
)


def _P(tx_px: float) -> np.ndarray:
    return np.column_stack([K, [tx_px, 0, 0]])


CALIB = OdometryCalib(_P(0), _P(-386.1448), _P(45.38225), _P(-337.2877), T_CAM0_FROM_LIDAR)
DRIVE = "2011_09_26_drive_0005_sync"


class Street(Sequence):
    """A street with two walls and a road, the ego driving 1 m a frame with a slight turn."""

    def __init__(self, n: int = 3):
        self.name, self._n, self.calib = "street", n, CALIB
        rng = np.random.default_rng(0)
        xs = rng.uniform(-20.0, 20.0 + n, 6000)
        wall = np.c_[xs, np.where(rng.random(6000) < 0.5, -6.0, 6.0), rng.uniform(-1.7, 2.0, 6000)]
        road = np.c_[rng.uniform(-20, 20 + n, 3000), rng.uniform(-6, 6, 3000), np.full(3000, -1.73)]
        self._world = np.r_[wall, road]

    def __len__(self) -> int:
        return self._n

    def pose(self, i: int) -> np.ndarray:
        return se3_from_xyz_rpy(1.0 * i, 0.0, 0.0, 0.0, 0.0, 0.02 * i)

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        pts = transform_points(invert_se3(self.pose(i)), self._world)
        intensity = np.full((len(pts), 1), 0.5)
        return Frame(i, np.c_[pts, intensity].astype(np.float32), self.pose(i), timestamp_s=0.1 * i)


def write_odometry_without_poses(root: Path, seq: str = "11", n: int = 3) -> Path:
    """``root/sequences/<seq>`` with scans, calib.txt and times.txt, and no poses/ at all."""
    street = Street(n)
    d = root / "sequences" / seq
    for i in range(n):
        write_velodyne_bin(d / "velodyne" / f"{i:06d}.bin", street.frame(i).points_lidar)
    write_odometry_calib(d / "calib.txt", CALIB)
    write_times(d / "times.txt", np.arange(n) * 0.1)
    return d


def eval_json(*argv: str) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["eval", *argv, "--json"]) == 0
    text = out.getvalue()
    assert text.count("\n") == 1  # exactly one JSON object on stdout
    return json.loads(text)


# the rows of --baselines off the twin: no gt_flow; "network" is the model's network flow
# without the pipeline's refinement
ROWS_WITHOUT_GT = [
    "model",
    "network",
    "zero",
    "dis",
    "farneback",
    "teacher",
    "teacher_search",
    "kiss_icp",
]
GT_TRAJECTORY_KEYS = ("are_1e3_deg_per_m", "ate_pct", "ate_m", "rpe_m", "rpe_deg", "n_segments")


def test_an_odometry_folder_without_poses_is_evaluated(tmp_path):
    write_odometry_without_poses(tmp_path)
    out = eval_json("--seq", "11", "--data", str(tmp_path), "--frames", "0:3", "--baselines")
    rows = {r["method"]: r for r in out["rows"]}
    assert list(rows) == ROWS_WITHOUT_GT
    for r in rows.values():
        assert all(r[k] is None for k in GT_TRAJECTORY_KEYS), r
        assert r["epe_static"] is None and r["iou_pct"] is None
        assert r["ms_per_pair"] is not None
    # the trajectories are set beside KISS-ICP's instead
    for name in ("model", "zero", "dis", "farneback"):
        vs = rows[name]["vs_kiss_icp"]
        assert np.isfinite(vs["ate_m"]) and np.isfinite(vs["rpe_m"]) and vs["n_segments"] == 0
    # the zero flow's trajectory stands still while KISS-ICP's drives off
    assert rows["zero"]["vs_kiss_icp"]["ate_m"] > 0.1
    notes = " ".join(out["notes"])
    assert str(tmp_path / "poses" / "11.txt") in notes and "does not exist" in notes
    assert "no per-point flow ground truth" in notes and "no labelled boxes" in notes
    assert out["comparison"] == []  # nothing to compare drift with


def test_agreement_metrics_of_two_known_trajectories():
    step = se3_from_xyz_rpy(-1.0, 0, 0, 0, 0, 0)  # T_{i+1}_from_i of 1 m forward
    still, driving = [np.eye(4)] * 2, [step] * 2
    m = agreement_metrics(range(4, 7), still, driving)
    assert m["ate_m"] == pytest.approx(np.sqrt(5 / 3)) and m["rpe_m"] == pytest.approx(1.0)
    assert m["n_segments"] == 0 and m["t_err_pct"] is None
    assert agreement_metrics(range(3), driving, driving)["ate_m"] == pytest.approx(0.0)


def test_a_sequence_without_poses_has_no_trajectory_metrics_and_says_why(tmp_path):
    from flowcore.kitti import open_kitti

    write_odometry_without_poses(tmp_path)
    seq = open_kitti(tmp_path, "11")
    assert not seq.has_poses and trajectory_metrics(seq, range(3), [np.eye(4)] * 2) == {}
    assert str(tmp_path / "poses/11.txt") in no_poses_note(seq)


def test_without_baselines_kiss_icp_still_runs_as_the_stand_in_reference(tmp_path):
    write_odometry_without_poses(tmp_path)
    out = eval_json("--seq", "11", "--data", str(tmp_path), "--frames", "0:3")
    assert [r["method"] for r in out["rows"]] == ["model", "network", "kiss_icp"]
    assert out["rows"][0]["vs_kiss_icp"]["ate_m"] is not None


def test_a_raw_drive_is_evaluated_against_its_oxts_poses(tmp_path):
    write_raw_drive_of(Street(), tmp_path, DRIVE)
    out = eval_json("--seq", DRIVE, "--data", str(tmp_path), "--frames", "0:3", "--baselines")
    rows = {r["method"]: r for r in out["rows"]}
    assert out["sequence"] == DRIVE and out["source"] == "kitti"
    assert list(rows) == ROWS_WITHOUT_GT
    for r in rows.values():
        assert r["ate_m"] is not None and r["rpe_m"] is not None and "vs_kiss_icp" not in r
        assert r["n_segments"] == 0  # 2 m of driving: no 100 m devkit segment
    # standing still misses the 1 m a frame the oxts poses give
    assert rows["zero"]["rpe_m"] == pytest.approx(1.0, abs=0.01)
    assert not any("ground-truth poses" in n for n in out["notes"])


def _tracking_without_scans(root: Path, seq: str = "0003", n: int = 3) -> Path:
    base = root / "training"
    calib = TrackingCalib(
        *(_P(t) for t in (0, -386.1448, 45.38225, -337.2877)),
        R_rect=np.eye(3),
        T_cam_from_velo=T_CAM0_FROM_LIDAR,
        T_velo_from_imu=se3_from_xyz_rpy(-0.81, 0.32, -0.80, 0, 0, 0),
    )
    write_tracking_calib(base / "calib" / f"{seq}.txt", calib)
    (base / "oxts").mkdir(parents=True)
    rows = [[49.011 + 1e-5 * i, 8.4237, 112.8, 0.0, 0.0, 0.5] + [0.0] * 24 for i in range(n)]
    (base / "oxts" / f"{seq}.txt").write_text("".join(" ".join(map(repr, r)) + "\n" for r in rows))
    return base / "velodyne" / seq


def _refused(capsys, argv: list[str], where: Path) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert re.match(
        rf"flowviz {argv[0]}: {re.escape(str(where))}: does not exist: .*no Velodyne scans", line
    ), line


def test_a_tracking_sequence_without_scans_is_refused_at_start(tmp_path, capsys):
    where = _tracking_without_scans(tmp_path)
    root = str(tmp_path)
    _refused(capsys, ["eval", "--seq", "0003", "--data", root], where)
    _refused(
        capsys,
        ["extract", "--seq", "0003", "--data", root, "--frame", "1", "--out", str(tmp_path / "x")],
        where,
    )
    _refused(
        capsys,
        ["serve", "--seq", "0003", "--data", root, "--port", "18931", "--viser-port", "18932"],
        where,
    )


def test_the_real_tracking_root_without_scans_is_refused_by_serve(shared_kitti, capsys):
    root = shared_kitti / "tracking"
    argv = ["serve", "--data", str(root), "--seq", "0000", "--port", "18933"]
    _refused(capsys, [*argv, "--viser-port", "18934"], root / "training/velodyne/0000")


def _camera_frames(pose: bool) -> tuple[Frame, Frame]:
    P2 = np.column_stack([[[120.0, 0, 80], [0, 120.0, 30], [0, 0, 1]], [0, 0, 0]])
    T = np.eye(4) if pose else None
    return tuple(
        Frame(i, np.zeros((0, 4), np.float32), T, P2=P2, T_cam2_from_lidar=np.eye(4))
        for i in (0, 1)
    )


def test_camera_extraction_without_poses_gives_the_unscaled_ego_motion():
    from flowcore.camera.flows import CameraPairFlow
    from flowcore.camera.pair import extract_camera_pair

    h, w = 60, 160
    K = np.array([[120.0, 0, 80], [0, 120.0, 30], [0, 0, 1]])
    rng = np.random.default_rng(0)
    depth = 8.0 + 30.0 * rng.random((h, w))
    ego = se3_from_xyz_rpy(0.02, 0.01, -1.0, 0.001, 0.004, -0.02)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    x2 = K @ (ego[:3, :3] @ (rays * depth.ravel()) + ego[:3, 3:])
    flow = (x2[:2] / x2[2] - np.stack([u.ravel(), v.ravel()])).reshape(2, h, w)
    pair_flow = CameraPairFlow(flow.astype(np.float32), np.ones((h, w), np.float32), "dis")
    r = extract_camera_pair(*_camera_frames(pose=False), pair_flow, None, depth=1)
    assert r.reference_norm_m is None
    level0 = r.record()["levels"][0]
    assert "scale_m" not in level0["motion"]  # no poses, no scale: the unit translation only
    with_poses = extract_camera_pair(*_camera_frames(pose=True), pair_flow, None, depth=1)
    assert with_poses.reference_norm_m == 0.0  # two equal poses: the scale is there, zero


def test_camera_eval_without_poses_says_it_needs_them():
    from flowcore.errors import FlowvizError
    from flowcore.eval.camera_runner import evaluate_camera

    class NoPoses(Sequence):
        name = "own"

        def __len__(self) -> int:
            return 2

        def frame(self, index: int) -> Frame:
            f = _camera_frames(pose=False)[self._check_index(index)]
            image = np.full((60, 160, 3), 90 + 40 * index, np.uint8)
            return Frame(
                f.index,
                f.points_lidar,
                None,
                image=image,
                P2=f.P2,
                T_cam2_from_lidar=f.T_cam2_from_lidar,
            )

    with pytest.raises(
        FlowvizError, match="frame 0 has no pose: the camera odometry takes its scale"
    ):
        evaluate_camera(NoPoses(), frames=range(2), progress=False, network=None)
