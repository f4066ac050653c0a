"""KITTI devkit drift, ATE and RPE on trajectories worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import se3_from_xyz_rpy
from flowcore.errors import DegenerateInputError
from flowcore.eval.odometry_metrics import SEGMENT_LENGTHS_M, compute_odometry_metrics

CONTRACT_KEYS = {
    "t_err_pct",
    "r_err_deg_per_m",
    "r_err_deg_per_100m",
    "ate_m",
    "rpe_m",
    "rpe_deg",
    "n_segments",
}


def poses_xy_yaw(xy_yaw) -> np.ndarray:
    """(T, 3) rows of x, y, yaw -> (T, 4, 4) planar poses."""
    return np.stack([se3_from_xyz_rpy(x, y, 0.0, 0.0, 0.0, yaw) for x, y, yaw in xy_yaw])


def metrics(poses_gt, poses_est, *, idx_gt=None, idx_est=None, align="none"):
    idx_gt = np.arange(len(poses_gt)) if idx_gt is None else np.asarray(idx_gt)
    idx_est = np.arange(len(poses_est)) if idx_est is None else np.asarray(idx_est)
    return compute_odometry_metrics(idx_gt, poses_gt, idx_est, poses_est, align=align)


def smooth_trajectory(n: int = 1200, rng_seed: int = 0) -> np.ndarray:
    """A curvy 3D drive of ~1 m steps with small roll/pitch, long enough for 800 m segments."""
    rng = np.random.default_rng(rng_seed)
    poses = [np.eye(4)]
    for _ in range(n - 1):
        step = se3_from_xyz_rpy(
            1.0,
            0.02 * rng.standard_normal(),
            0.01 * rng.standard_normal(),
            *(0.002 * rng.standard_normal(2)),
            0.01 * np.sin(len(poses) / 80.0),
        )
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def test_three_poses_with_lateral_error():
    # GT drives 0, 100, 200 m along x; the estimate drifts 1 m left per frame.
    gt = poses_xy_yaw([(0, 0, 0), (100, 0, 0), (200, 0, 0)])
    est = poses_xy_yaw([(0, 0, 0), (100, 1, 0), (200, 2, 0)])
    m = metrics(gt, est)
    assert CONTRACT_KEYS <= m.keys()
    # Only the 100 m segment from frame 0 fits, ending at frame 2 (the first frame whose
    # distance 200 m exceeds 0 + 100): error translation (0, -2) m -> 2 m / 100 m = 2 %.
    assert m["n_segments"] == 1
    assert m["t_err_pct"] == pytest.approx(2.0)
    assert m["r_err_deg_per_m"] == pytest.approx(0.0, abs=1e-12)
    assert m["r_err_deg_per_100m"] == pytest.approx(0.0, abs=1e-10)
    # Position errors 0, 1, 2 m -> RMSE sqrt(5/3).
    assert m["ate_m"] == pytest.approx(np.sqrt(5.0 / 3.0))
    # Each consecutive motion is 1 m off sideways, never rotated.
    assert m["rpe_m"] == pytest.approx(1.0)
    assert m["rpe_deg"] == pytest.approx(0.0, abs=1e-9)
    assert [row["n_segments"] for row in m["per_length"]] == [1, 0, 0, 0, 0, 0, 0, 0]
    assert m["per_length"][1]["t_err_pct"] is None


def test_three_poses_with_final_yaw_error():
    theta = 0.01  # rad, only the last estimated pose is turned
    gt = poses_xy_yaw([(0, 0, 0), (100, 0, 0), (200, 0, 0)])
    est = poses_xy_yaw([(0, 0, 0), (100, 0, 0), (200, 0, theta)])
    m = metrics(gt, est)
    # The segment 0 -> 2 differs by a rotation of theta and no translation: theta / 100 m.
    assert m["t_err_pct"] == pytest.approx(0.0, abs=1e-12)
    assert m["r_err_deg_per_m"] == pytest.approx(np.degrees(theta) / 100.0, rel=1e-6)
    assert m["r_err_deg_per_100m"] == pytest.approx(np.degrees(theta), rel=1e-6)
    assert m["ate_m"] == pytest.approx(0.0, abs=1e-12)
    # Pairs (0,1) exact, (1,2) off by theta: mean theta / 2.
    assert m["rpe_deg"] == pytest.approx(np.degrees(theta) / 2.0, rel=1e-6)
    assert m["rpe_m"] == pytest.approx(0.0, abs=1e-12)


def test_identical_trajectories_give_zero_everything():
    gt = smooth_trajectory()
    m = metrics(gt, gt.copy())
    assert m["n_segments"] > 100
    for key in ("t_err_pct", "r_err_deg_per_m", "ate_m", "rpe_m", "rpe_deg"):
        assert m[key] == pytest.approx(0.0, abs=1e-6), key


def test_constant_scale_drift_on_a_straight_kilometre_is_one_percent():
    x = np.arange(1001, dtype=np.float64)  # a pose every metre, frames 0..1000
    gt = poses_xy_yaw([(xi, 0, 0) for xi in x])
    est = poses_xy_yaw([(1.01 * xi, 0, 0) for xi in x])
    m = metrics(gt, est)
    # By hand: a segment of nominal length L from start s ends at s + L + 1 (the devkit wants
    # distance strictly greater than L), so it spans L + 1 m and errs by 0.01 (L + 1) m;
    # starts s = 0, 10, ... with s + L + 1 <= 1000.
    counts = {L: (999 - L) // 10 + 1 for L in SEGMENT_LENGTHS_M}
    expected = sum(c * 1.0 * (L + 1) / L for L, c in counts.items()) / sum(counts.values())
    assert m["n_segments"] == sum(counts.values())
    assert [row["n_segments"] for row in m["per_length"]] == list(counts.values())
    assert m["t_err_pct"] == pytest.approx(expected, rel=1e-9)
    assert m["t_err_pct"] == pytest.approx(1.0, abs=0.01)
    assert m["per_length"][0]["t_err_pct"] == pytest.approx(1.01)
    assert m["r_err_deg_per_m"] == pytest.approx(0.0, abs=1e-12)
    assert m["rpe_m"] == pytest.approx(0.01)
    # 'scale' alignment finds the factor 1 / 1.01 and removes every error.
    s = metrics(gt, est, align="scale")
    assert s["align_scale"] == pytest.approx(1 / 1.01)
    assert s["t_err_pct"] == pytest.approx(0.0, abs=1e-9)
    assert s["ate_m"] == pytest.approx(0.0, abs=1e-9)


def test_short_trajectory_has_no_segment_but_ate_and_rpe():
    gt = poses_xy_yaw([(0, 0, 0), (10, 0, 0), (20, 0, 0)])
    est = poses_xy_yaw([(0, 0, 0), (10, 0, 0), (20, 3, 0)])
    m = metrics(gt, est)
    assert m["n_segments"] == 0
    assert (
        m["t_err_pct"] is None and m["r_err_deg_per_m"] is None and m["r_err_deg_per_100m"] is None
    )
    assert m["ate_m"] == pytest.approx(np.sqrt(9.0 / 3.0))
    assert m["rpe_m"] == pytest.approx(1.5)  # (0 + 3) / 2


def test_missing_estimated_frames_are_skipped_not_misaligned():
    gt = smooth_trajectory(600)
    keep = np.setdiff1d(np.arange(600), [3, 4, 5, 57, 200, 201, 333, 598])
    m = metrics(gt, gt[keep], idx_est=keep)
    for key in ("t_err_pct", "r_err_deg_per_m", "ate_m", "rpe_m", "rpe_deg"):
        assert m[key] == pytest.approx(0.0, abs=1e-6), key
    assert m["n_frames"] == len(keep)
    # pairs (i, i+1) both present: 599 minus those touching a dropped frame,
    # 4 (2-3 .. 5-6) + 2 (57) + 3 (199-200 .. 201-202) + 2 (333) + 2 (598)
    assert m["n_rpe_pairs"] == 599 - 13
    # Matching by line position instead would pair frame 6 with ground-truth frame 3, etc.
    wrong = metrics(gt, gt[keep], idx_est=np.arange(len(keep)))
    assert wrong["ate_m"] > 1.0


def test_missing_frame_by_hand():
    gt = poses_xy_yaw([(0, 0, 0), (100, 0, 0), (200, 0, 0)])
    est = poses_xy_yaw([(0, 0, 0), (200, 2, 0)])  # frame 1 absent
    m = metrics(gt, est, idx_est=[0, 2])
    assert m["n_segments"] == 1 and m["t_err_pct"] == pytest.approx(2.0)
    assert m["ate_m"] == pytest.approx(np.sqrt(4.0 / 2.0))
    assert m["rpe_m"] is None and m["rpe_deg"] is None and m["n_rpe_pairs"] == 0


def test_both_are_re_expressed_relative_to_the_estimates_first_frame():
    gt = poses_xy_yaw([(0, 0, 0), (100, 0, 0), (200, 0, 0), (300, 0, 0)])
    # the estimate starts at frame 1, in a world of its own (rotated 90 deg, shifted)
    est = poses_xy_yaw([(5, 7, np.pi / 2), (5, 107, np.pi / 2), (5, 207, np.pi / 2)])
    m = metrics(gt, est, idx_est=[1, 2, 3])
    assert m["ate_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["n_frames"] == 3 and m["n_segments"] == 1  # 1 -> 3 only
    assert m["t_err_pct"] == pytest.approx(0.0, abs=1e-9)


def test_rigid_alignment_leaves_drift_and_rpe_and_lowers_ate():
    gt = smooth_trajectory(900)
    rng = np.random.default_rng(1)
    est = gt.copy()
    est[:, :3, 3] += np.cumsum(0.05 * rng.standard_normal((900, 3)), axis=0)
    est = est @ np.stack([se3_from_xyz_rpy(0, 0, 0, *(0.01 * rng.standard_normal(3))) for _ in est])
    none, rigid = metrics(gt, est), metrics(gt, est, align="6dof")
    for key in ("t_err_pct", "r_err_deg_per_m", "rpe_m", "rpe_deg"):
        assert rigid[key] == pytest.approx(none[key], rel=1e-6), key
    assert rigid["ate_m"] < none["ate_m"]
    assert rigid["align_scale"] == 1.0


def test_degenerate_and_bad_inputs():
    gt = poses_xy_yaw([(0, 0, 0), (1, 0, 0)])
    with pytest.raises(DegenerateInputError, match="first frame 5"):
        metrics(gt, gt, idx_est=[5, 6])
    with pytest.raises(DegenerateInputError, match="empty"):
        metrics(gt, np.zeros((0, 4, 4)))
    with pytest.raises(DegenerateInputError, match="more than once"):
        metrics(gt, gt, idx_est=[0, 0])
    with pytest.raises(ValueError, match="unknown alignment"):
        metrics(gt, gt, align="9dof")
    with pytest.raises(ValueError, match=r"\(T,4,4\)"):
        compute_odometry_metrics(np.arange(2), np.zeros((2, 3, 4)), np.arange(2), gt)
    # a straight line leaves the roll about it free: Umeyama has no unique answer
    line = poses_xy_yaw([(x, 0, 0) for x in range(10)])
    with pytest.raises(DegenerateInputError, match="collinear"):
        metrics(line, line, align="7dof")
