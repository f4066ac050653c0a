"""Aligning an estimated trajectory to the ground truth before the metrics.

Umeyama, "Least-squares estimation of transformation parameters between two point
patterns", IEEE TPAMI 13(4), 1991: the similarity (c, R, t) minimising
``1/n sum |y_i - (c R x_i + t)|^2`` in closed form (eq. 34-43). ``scale`` is the
best single factor on positions measured from the common origin (monocular-style scale).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flowcore.errors import DegenerateInputError


@dataclass(frozen=True)
class Similarity:
    """``p' = scale * R @ p + t``. R (m, m), t (m,)."""

    scale: float
    R: np.ndarray
    t: np.ndarray

    @staticmethod
    def identity(m: int = 3) -> Similarity:
        return Similarity(1.0, np.eye(m), np.zeros(m))

    def apply_to_poses(self, poses: np.ndarray) -> np.ndarray:
        """(T, 4, 4) poses -> (T, 4, 4): rotations ``R @ R_i``, positions ``s R p_i + t``.

        The result stays a rigid pose (the scale acts on positions only, as evo does).
        """
        out = np.array(poses, dtype=np.float64, copy=True)
        out[:, :3, :3] = self.R @ out[:, :3, :3]
        out[:, :3, 3] = self.scale * out[:, :3, 3] @ self.R.T + self.t
        return out


def umeyama(src: np.ndarray, dst: np.ndarray, *, with_scale: bool) -> Similarity:
    """Similarity that maps ``src`` onto ``dst`` in the least-squares sense (Umeyama 1991).

    Args:
        src: (N, m) points x_i (the estimate's positions).
        dst: (N, m) points y_i (the ground truth's positions).
        with_scale: estimate c (eq. 42); otherwise c = 1 (a rigid fit).

    Raises:
        DegenerateInputError: the cross-covariance has rank < m - 1 (e.g. collinear points
            in 3D: the rotation about the line is undetermined), or too few points.
    """
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    if x.ndim != 2 or x.shape != y.shape:
        raise ValueError(
            f"expected two (N,m) point sets of equal shape, got {x.shape} and {y.shape}"
        )
    n, m = x.shape
    if n < 2:
        raise DegenerateInputError(f"Umeyama alignment needs at least 2 points, got {n}")
    mu_x, mu_y = x.mean(axis=0), y.mean(axis=0)  # eq. 34, 35
    xc, yc = x - mu_x, y - mu_y
    var_x = float((xc**2).sum() / n)  # eq. 36
    cov = yc.T @ xc / n  # eq. 38: Sigma_xy
    U, d, Vt = np.linalg.svd(cov)
    tol = max(d.max(initial=0.0), 1e-300) * m * np.finfo(np.float64).eps
    if np.count_nonzero(d > tol) < m - 1 or var_x == 0.0:
        raise DegenerateInputError(
            f"Umeyama alignment is undetermined: cross-covariance singular values {d.tolist()} "
            f"(rank < {m - 1}; are the positions collinear or constant?)"
        )
    # eq. 39 / 43: flip the last axis when det(U) det(V) = -1, so that R is a rotation
    S = np.ones(m)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[-1] = -1.0
    R = (U * S) @ Vt  # eq. 40
    c = float((d * S).sum() / var_x) if with_scale else 1.0  # eq. 42
    t = mu_y - c * R @ mu_x  # eq. 41
    return Similarity(c, R, t)


def best_scale(src: np.ndarray, dst: np.ndarray) -> Similarity:
    """``argmin_s sum |y_i - s x_i|^2 = sum x_i.y_i / sum |x_i|^2`` on (N, m) positions."""
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    if x.ndim != 2 or x.shape != y.shape:
        raise ValueError(
            f"expected two (N,m) point sets of equal shape, got {x.shape} and {y.shape}"
        )
    denom = float((x * x).sum())
    if denom == 0.0:
        raise DegenerateInputError(
            "scale alignment is undetermined: the estimate never leaves its origin"
        )
    m = x.shape[1]
    return Similarity(float((x * y).sum()) / denom, np.eye(m), np.zeros(m))


# the --align choices of `flowviz eval-odometry`: (src positions, dst positions) -> Similarity
ALIGNERS: dict[str, Callable[[np.ndarray, np.ndarray], Similarity]] = {
    "none": lambda x, y: Similarity.identity(x.shape[1]),
    "scale": best_scale,
    "6dof": lambda x, y: umeyama(x, y, with_scale=False),
    "7dof": lambda x, y: umeyama(x, y, with_scale=True),
}


def align_poses(
    poses_est: np.ndarray, poses_gt: np.ndarray, *, method: str
) -> tuple[np.ndarray, Similarity]:
    """Align (T, 4, 4) estimated poses to (T, 4, 4) matched ground truth by their positions.

    Returns the aligned (T, 4, 4) estimate and the similarity applied.
    """
    if method not in ALIGNERS:
        raise ValueError(f"unknown alignment {method!r}; expected one of {sorted(ALIGNERS)}")
    est = np.asarray(poses_est, dtype=np.float64)
    gt = np.asarray(poses_gt, dtype=np.float64)
    if est.shape != gt.shape or est.shape[1:] != (4, 4):
        raise ValueError(
            f"expected two (T,4,4) pose arrays of equal shape, got {est.shape} and {gt.shape}"
        )
    sim = ALIGNERS[method](est[:, :3, 3], gt[:, :3, 3])
    return sim.apply_to_poses(est), sim
