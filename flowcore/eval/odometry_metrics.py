"""KITTI odometry metrics: devkit drift, ATE and consecutive-frame RPE.

Drift follows the KITTI odometry devkit (``evaluate_odometry.cpp``), reimplemented:

- path distance ``dist[i]`` accumulates ground-truth translations frame to frame;
- a segment starts every 10 frames; for each length L in 100, 200, ..., 800 m it ends at
  the first frame whose distance exceeds ``dist[start] + L`` (strictly), or is dropped;
- ``E = inv(inv(P_est_a) P_est_b) @ (inv(P_gt_a) P_gt_b)``; ``t_err = |t(E)| / L``,
  ``r_err = acos(max(min((trace(R(E)) - 1) / 2, 1), -1)) / L``;
- the result is the mean over all segments of all lengths (not the mean of the per-length
  means). The paper's "ATE %" is ``t_err_pct``, its "ARE 1e-3 deg/m" is
  ``1000 * r_err_deg_per_m``.

Frames are matched by index (see :func:`match_frames`): a frame the estimate lacks is
skipped, never paired with the wrong ground truth. With every frame present the segments are
exactly the devkit's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.errors import DegenerateInputError
from flowcore.eval.alignment import align_poses

SEGMENT_LENGTHS_M = (100, 200, 300, 400, 500, 600, 700, 800)  # devkit `lengths`
SEGMENT_STEP_FRAMES = 10  # devkit `step_size`


def _inv(T: np.ndarray) -> np.ndarray:
    # A general inverse, as the devkit's Matrix::inv: KITTI files hold 7 significant digits,
    # so R^T R - I ~ 1e-6 and the transpose-based inverse would leave a rotation error of
    # ~1e-3 rad between two identical trajectories (acos is steep near 1).
    return np.linalg.inv(T)


@dataclass(frozen=True)
class MatchedTrajectories:
    """Both trajectories on the frames they share, relative to the estimate's first frame.

    Attributes:
        frame_idx: (M,) int64 sorted frame indices present in both.
        poses_gt: (M, 4, 4) ``inv(P_gt[first]) @ P_gt``.
        poses_est: (M, 4, 4) ``inv(P_est[first]) @ P_est``.
        dist_gt_m: (M,) ground-truth path distance from the first frame, accumulated over
            every ground-truth frame (also those the estimate lacks), metres.
        n_est_unmatched: estimated frames absent from the ground truth (ignored).
    """

    frame_idx: np.ndarray
    poses_gt: np.ndarray
    poses_est: np.ndarray
    dist_gt_m: np.ndarray
    n_est_unmatched: int


def _sorted_checked(
    frame_idx: np.ndarray, poses: np.ndarray, what: str
) -> tuple[np.ndarray, np.ndarray]:
    idx = np.asarray(frame_idx, dtype=np.int64)
    P = np.asarray(poses, dtype=np.float64)
    if idx.ndim != 1 or P.shape != (len(idx), 4, 4):
        raise ValueError(
            f"{what}: expected frame_idx (T,) and poses (T,4,4), got {idx.shape} and {P.shape}"
        )
    if len(idx) == 0:
        raise DegenerateInputError(f"{what} trajectory is empty")
    order = np.argsort(idx, kind="stable")
    idx, P = idx[order], P[order]
    dup = idx[1:][idx[1:] == idx[:-1]]
    if len(dup):
        raise DegenerateInputError(f"{what}: frame index {int(dup[0])} appears more than once")
    return idx, P


def match_frames(
    frame_idx_gt: np.ndarray, poses_gt: np.ndarray, frame_idx_est: np.ndarray, poses_est: np.ndarray
) -> MatchedTrajectories:
    """Pair frames by index; re-express both relative to the estimate's first frame.

    Ground-truth frames before that frame are dropped; estimated frames the ground truth
    lacks are ignored. Raises DegenerateInputError when the first estimated frame has no
    ground truth.
    """
    gi, G = _sorted_checked(frame_idx_gt, poses_gt, "ground truth")
    ei, E = _sorted_checked(frame_idx_est, poses_est, "estimate")
    first = ei[0]
    if first not in set(gi.tolist()):
        raise DegenerateInputError(
            f"the estimate's first frame {int(first)} has no ground-truth pose"
        )
    keep = gi >= first
    gi, G = gi[keep], G[keep]
    step = np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1)
    dist_all = np.concatenate([[0.0], np.cumsum(step)])  # devkit trajectoryDistances
    common, in_gt, in_est = np.intersect1d(gi, ei, assume_unique=True, return_indices=True)
    G0_inv, E0_inv = _inv(G[0]), _inv(E[0])
    return MatchedTrajectories(
        frame_idx=common,
        poses_gt=G0_inv @ G[in_gt],
        poses_est=E0_inv @ E[in_est],
        dist_gt_m=dist_all[in_gt],
        n_est_unmatched=len(ei) - len(common),
    )


def relative_pose_errors(
    poses_gt: np.ndarray, poses_est: np.ndarray, a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (rad) of ``inv(inv(E_a) E_b) @ inv(G_a) G_b``.

    Args:
        poses_gt, poses_est: (M, 4, 4). a, b: (S,) int index arrays into them.

    Returns:
        (S,) translation norms and (S,) rotation angles (devkit ``rotationError``).
    """
    d_gt = _inv(poses_gt[a]) @ poses_gt[b]
    d_est = _inv(poses_est[a]) @ poses_est[b]
    err = _inv(d_est) @ d_gt
    t = np.linalg.norm(err[:, :3, 3], axis=1)
    cos = 0.5 * (np.trace(err[:, :3, :3], axis1=1, axis2=2) - 1.0)
    r = np.arccos(np.clip(cos, -1.0, 1.0))
    return t, r


def drift_segments(m: MatchedTrajectories) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Devkit segments per length: [(length_m, t_err (S,) m/m, r_err (S,) rad/m), ...].

    Segments start at matched frames ``first + 10 k`` and end at the first matched frame
    whose ground-truth distance exceeds the start's plus the length.
    """
    starts = np.flatnonzero((m.frame_idx - m.frame_idx[0]) % SEGMENT_STEP_FRAMES == 0)
    out = []
    for length in SEGMENT_LENGTHS_M:
        # dist is non-decreasing, so the first index with dist > target is a right bisection
        ends = np.searchsorted(m.dist_gt_m, m.dist_gt_m[starts] + length, side="right")
        ok = ends < len(m.frame_idx)
        t, r = relative_pose_errors(m.poses_gt, m.poses_est, starts[ok], ends[ok])
        out.append((length, t / length, r / length))
    return out


def _mean_or_none(x: np.ndarray, factor: float = 1.0) -> float | None:
    return float(x.mean() * factor) if len(x) else None


def compute_odometry_metrics(
    frame_idx_gt: np.ndarray,
    poses_gt: np.ndarray,
    frame_idx_est: np.ndarray,
    poses_est: np.ndarray,
    *,
    align: str = "none",
) -> dict:
    """The ``flowviz eval-odometry`` numbers (DESIGN.md contract) for two trajectories.

    Args:
        frame_idx_gt: (Tg,) int frame indices; poses_gt: (Tg, 4, 4) ``T_world_from_cam0``.
        frame_idx_est: (Te,) int; poses_est: (Te, 4, 4).
        align: ``none`` (devkit), ``scale``, ``6dof`` (Umeyama) or ``7dof`` (Umeyama with
            scale), fitted on matched positions and applied to the estimate before every metric.

    Returns:
        JSON-ready dict: ``t_err_pct``, ``r_err_deg_per_m``, ``r_err_deg_per_100m``,
        ``n_segments`` (drift; None / 0 when no segment fits), ``ate_m`` (position RMSE),
        ``rpe_m``, ``rpe_deg`` (mean over pairs of frames i, i+1 both present; None without
        any), plus ``n_frames``, ``n_rpe_pairs``, ``n_est_unmatched``, ``align``,
        ``align_scale`` and ``per_length`` (one dict per segment length).
    """
    m = match_frames(frame_idx_gt, poses_gt, frame_idx_est, poses_est)
    est, sim = align_poses(m.poses_est, m.poses_gt, method=align)
    m = MatchedTrajectories(m.frame_idx, m.poses_gt, est, m.dist_gt_m, m.n_est_unmatched)

    per_length, t_all, r_all = [], [], []
    for length, t, r in drift_segments(m):
        per_length.append(
            {
                "length_m": length,
                "n_segments": len(t),
                "t_err_pct": _mean_or_none(t, 100.0),
                "r_err_deg_per_m": _mean_or_none(r, 180.0 / np.pi),
            }
        )
        t_all.append(t)
        r_all.append(r)
    t_cat, r_cat = np.concatenate(t_all), np.concatenate(r_all)

    pos_err = est[:, :3, 3] - m.poses_gt[:, :3, 3]
    ate = float(np.sqrt((pos_err**2).sum(axis=1).mean()))

    a = np.flatnonzero(np.diff(m.frame_idx) == 1)
    rpe_t, rpe_r = relative_pose_errors(m.poses_gt, est, a, a + 1)

    r_deg_per_m = _mean_or_none(r_cat, 180.0 / np.pi)
    return {
        "t_err_pct": _mean_or_none(t_cat, 100.0),
        "r_err_deg_per_m": r_deg_per_m,
        "r_err_deg_per_100m": None if r_deg_per_m is None else 100.0 * r_deg_per_m,
        "ate_m": ate,
        "rpe_m": _mean_or_none(rpe_t),
        "rpe_deg": _mean_or_none(rpe_r, 180.0 / np.pi),
        "n_segments": len(t_cat),
        "n_frames": len(m.frame_idx),
        "n_rpe_pairs": len(a),
        "n_est_unmatched": m.n_est_unmatched,
        "align": align,
        "align_scale": sim.scale,
        "per_length": per_length,
    }
