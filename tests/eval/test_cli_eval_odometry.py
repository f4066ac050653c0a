"""``flowviz eval-odometry`` through the dispatcher: files in, one JSON object out."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowcore.cli import main
from flowcore.conventions import se3_from_xyz_rpy
from flowcore.kitti.formats import read_poses_indexed, write_poses

CONTRACT_KEYS = {
    "t_err_pct",
    "r_err_deg_per_m",
    "r_err_deg_per_100m",
    "ate_m",
    "rpe_m",
    "rpe_deg",
    "n_segments",
}


def run_json(capsys, *argv: str) -> dict:
    assert main(["eval-odometry", *argv, "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # exactly one JSON object on stdout
    return json.loads(out)


def write_13(path, frame_idx, poses) -> None:
    path.write_text(
        "".join(
            f"{i} " + " ".join(repr(float(v)) for v in T[:3, :4].ravel()) + "\n"
            for i, T in zip(frame_idx, poses, strict=True)
        )
    )


def hand_trajectories():
    gt = np.stack([se3_from_xyz_rpy(x, 0, 0, 0, 0, 0) for x in (0, 100, 200)])
    est = np.stack([se3_from_xyz_rpy(x, y, 0, 0, 0, 0) for x, y in ((0, 0), (100, 1), (200, 2))])
    return gt, est


def test_json_output_follows_the_contract(tmp_path, capsys):
    gt, est = hand_trajectories()
    write_poses(tmp_path / "gt.txt", gt)
    write_poses(tmp_path / "est.txt", est)
    m = run_json(capsys, "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "est.txt"))
    assert CONTRACT_KEYS <= m.keys()
    assert m["t_err_pct"] == pytest.approx(2.0) and m["n_segments"] == 1
    assert m["ate_m"] == pytest.approx(np.sqrt(5 / 3))


def test_twelve_and_thirteen_columns_give_identical_results(tmp_path, capsys):
    gt, est = hand_trajectories()
    write_poses(tmp_path / "gt.txt", gt)
    write_poses(tmp_path / "est12.txt", est)
    write_13(tmp_path / "est13.txt", range(3), est)
    write_13(tmp_path / "gt13.txt", range(3), gt)
    a = run_json(capsys, "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "est12.txt"))
    b = run_json(capsys, "--gt", str(tmp_path / "gt13.txt"), "--est", str(tmp_path / "est13.txt"))
    assert a == b


def test_thirteen_columns_with_a_gap(tmp_path, capsys):
    gt, est = hand_trajectories()
    write_poses(tmp_path / "gt.txt", gt)
    write_13(tmp_path / "est.txt", [0, 2], est[[0, 2]])
    m = run_json(capsys, "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "est.txt"))
    assert m["n_frames"] == 2 and m["t_err_pct"] == pytest.approx(2.0) and m["rpe_m"] is None


def test_text_table(tmp_path, capsys):
    gt, est = hand_trajectories()
    write_poses(tmp_path / "gt.txt", gt)
    write_poses(tmp_path / "est.txt", est)
    assert (
        main(
            ["eval-odometry", "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "est.txt")]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "translation drift  2.0000 %" in out and "n/a" in out  # 200..800 m have no segment


@pytest.mark.parametrize(
    "content, problem",
    [("1 2 3\n", "expected 12 numbers"), ("0 0 0 0 0 0 0 0 0 0 0 x\n", "not a number")],
)
def test_bad_file_exits_2_with_one_line(tmp_path, capsys, content, problem):
    write_poses(tmp_path / "gt.txt", hand_trajectories()[0])
    (tmp_path / "bad.txt").write_text(content)
    assert (
        main(
            [
                "eval-odometry",
                "--gt",
                str(tmp_path / "gt.txt"),
                "--est",
                str(tmp_path / "bad.txt"),
                "--json",
            ]
        )
        == 2
    )
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.strip()
    assert "\n" not in err and "bad.txt:1" in err and problem in err


def test_missing_file_and_degenerate_trajectories_exit_2(tmp_path, capsys):
    write_poses(tmp_path / "gt.txt", hand_trajectories()[0])
    assert (
        main(
            ["eval-odometry", "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "none.txt")]
        )
        == 2
    )
    assert "none.txt" in capsys.readouterr().err
    write_13(tmp_path / "late.txt", [7], hand_trajectories()[1][:1])
    assert (
        main(
            ["eval-odometry", "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "late.txt")]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "late.txt" in err and "first frame 7" in err


def perturbed(
    poses: np.ndarray, *, scale: float = 1.0, yaw_per_frame_rad: float = 0.0
) -> np.ndarray:
    """Re-chain a trajectory with each relative motion's translation scaled and a yaw (about
    the camera's y axis, KITTI's vertical) added after it."""
    D = np.linalg.inv(poses[:-1]) @ poses[1:]
    D[:, :3, 3] *= scale
    c, s = np.cos(yaw_per_frame_rad), np.sin(yaw_per_frame_rad)
    Y = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])
    out = [poses[0]]
    for d in D:
        out.append(out[-1] @ d @ Y)
    return np.stack(out)


def test_real_kitti_09_scaled_by_one_percent(shared_kitti, tmp_path, capsys):
    gt_path = shared_kitti / "poses" / "09.txt"
    _, gt = read_poses_indexed(gt_path)
    write_poses(tmp_path / "est.txt", perturbed(gt, scale=1.01))
    m = run_json(capsys, "--gt", str(gt_path), "--est", str(tmp_path / "est.txt"))
    step_m = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    # every relative motion is 1 % too long and not turned
    assert m["rpe_m"] == pytest.approx(0.01 * step_m.mean(), rel=1e-6)
    assert m["rpe_deg"] == pytest.approx(0.0, abs=1e-5)
    assert m["r_err_deg_per_m"] == pytest.approx(0.0, abs=1e-6)
    # A segment errs by 1 % of its chord |p_b - p_a|, shorter than its path on the curves of
    # 09; the devkit's loops, written out plainly, give the expected mean.
    dist = np.r_[0.0, np.cumsum(step_m)]
    expected = []
    for a in range(0, len(gt), 10):
        for length in (100, 200, 300, 400, 500, 600, 700, 800):
            beyond = np.flatnonzero(dist > dist[a] + length)
            if len(beyond):
                b = beyond[0]
                expected.append(np.linalg.norm(gt[b, :3, 3] - gt[a, :3, 3]) / length)
    assert m["n_segments"] == len(expected)
    assert m["t_err_pct"] == pytest.approx(np.mean(expected), rel=1e-6)
    assert 0.5 < m["t_err_pct"] < 1.0
    assert m["n_segments"] > 900
    # scale alignment finds 1 / 1.01 and leaves nothing
    s = run_json(
        capsys, "--gt", str(gt_path), "--est", str(tmp_path / "est.txt"), "--align", "scale"
    )
    assert s["align_scale"] == pytest.approx(1 / 1.01, rel=1e-6)
    assert s["t_err_pct"] == pytest.approx(0.0, abs=1e-6) and s["ate_m"] == pytest.approx(
        0.0, abs=1e-4
    )


def test_real_kitti_09_with_constant_yaw_drift(shared_kitti, tmp_path, capsys):
    gt_path = shared_kitti / "poses" / "09.txt"
    _, gt = read_poses_indexed(gt_path)
    delta_deg = 0.01
    write_poses(tmp_path / "est.txt", perturbed(gt, yaw_per_frame_rad=np.radians(delta_deg)))
    m = run_json(capsys, "--gt", str(gt_path), "--est", str(tmp_path / "est.txt"))
    # each relative motion is off by exactly the extra yaw, with no translation error
    assert m["rpe_deg"] == pytest.approx(delta_deg, rel=1e-4)
    assert m["rpe_m"] == pytest.approx(0.0, abs=1e-6)
    # a segment of L metres spans about L / (mean step) frames, each adding delta
    step_m = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).mean()
    assert m["r_err_deg_per_m"] == pytest.approx(delta_deg / step_m, rel=0.03)
    assert m["r_err_deg_per_100m"] == pytest.approx(100 * m["r_err_deg_per_m"])
    assert m["t_err_pct"] > 1.0  # the heading error bends the path
