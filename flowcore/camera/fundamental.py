"""The 8-point fundamental matrix of a flow and the reference mask (paper Sec. IV).

The paper regularises the learned motion mask towards a reference mask: "we calculate the
epipolar error with the 8 point algorithm (Hartley 2003) for each pixel and apply a soft
threshold onto it". Here:

1. correspondences x1 -> x1 + f(x1) of the valid pixels (:func:`flow_correspondences`),
   subsampled to ``max_points`` with a fixed seed;
2. a robust start (OpenCV ``FM_RANSAC`` on the subsample, inlier distance
   ``ransac_threshold_px``): the plain 8-point least squares over every pixel would be
   pulled by the moving objects the mask is meant to find;
3. the 8-point algorithm proper (OpenCV ``FM_8POINT``, Hartley-normalised linear least
   squares with the rank-2 constraint, H&Z Alg. 11.1) on the inliers of the current F
   among all valid pixels (subsampled to ``max_points``), ``refit_iters`` times;
4. each pixel's epipolar error under that F (:func:`flowcore.camera.geometry.epipolar_error`)
   and the soft threshold :func:`reference_mask`.

``method="8point"`` skips step 2 (the 8-point algorithm on all pixels, as literally in the
paper) and ``method="ransac"`` keeps RANSAC's F without refits.

Reference mask (decision, the paper gives no form or number): the same soft threshold as
the grid's motion mask (``flowcore.losses.masks.motion_mask``, 1 - tanh(u)) on the squared
error in units of a scale tau, m_ref = 1 - tanh((e / tau)^2): 1 at e = 0, 0.5 at e = 0.74
tau, 0.24 at tau, 0.03 at 1.5 tau. tau = ``REFERENCE_SCALE_PX`` = 1 px at the twin's
default image scale 0.5 (621 x 188; 2 px in full-size KITTI images): the ground-truth
flow's static pixels lie within 1e-5 px of their epipolar lines, DIS flow's median static
error is ~0.1-0.2 px (docs/camera_pipeline.md), while an object moving 1 m/s across the view
at 20 m is ~1.8 px off its line at f = 359 px.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import torch

from flowcore.camera.geometry import epipolar_error
from flowcore.errors import DegenerateInputError
from flowcore.losses.masks import motion_mask

REFERENCE_SCALE_PX = 1.0
FundamentalMethod = Literal["8point", "ransac", "ransac+8point"]


def flow_correspondences(
    flow: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    max_points: int | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel correspondences of a dense flow.

    Args:
        flow: (2, H, W) flow_2_from_1 in pixels (du, dv); non-finite pixels are skipped.
        valid: (H, W) bool (or weights > 0), the pixels to use; default all.
        max_points: keep at most this many, drawn uniformly without replacement with
            ``seed`` (sorted, so the result is reproducible).

    Returns:
        flat (N,) int64 indices into H * W, x1 (N, 2) and x2 = x1 + f (N, 2) float64 (u, v).
    """
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ValueError(f"flow must be (2, H, W), got {flow.shape}")
    h, w = flow.shape[1:]
    ok = np.isfinite(flow).all(0)
    if valid is not None:
        valid = np.asarray(valid)
        if valid.shape != (h, w):
            raise ValueError(f"valid must be (H, W) = {(h, w)}, got {valid.shape}")
        ok &= valid > 0
    flat = np.flatnonzero(ok)
    if max_points is not None and len(flat) > max_points:
        flat = np.sort(np.random.default_rng(seed).choice(flat, max_points, replace=False))
    v, u = np.divmod(flat, w)
    x1 = np.stack([u, v], 1).astype(np.float64)
    f = flow.reshape(2, -1)[:, flat].T.astype(np.float64)
    return flat, x1, x1 + f


def point_epipolar_error(x1: np.ndarray, x2: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(N,) distance (px) of x2 from the line F x1, for (N, 2) point pairs (the numpy
    counterpart of :func:`flowcore.camera.geometry.epipolar_error`)."""
    x1h = np.concatenate([x1, np.ones((len(x1), 1))], 1)
    lines = x1h @ np.asarray(F, dtype=np.float64).T  # (N, 3)
    num = np.abs((lines[:, :2] * x2).sum(1) + lines[:, 2])
    return num / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)


def dense_epipolar_error(flow: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(H, W) float64 epipolar error (px) of a (2, H, W) flow under F (3, 3); NaN where
    the flow is not finite."""
    t = torch.from_numpy(np.asarray(flow, dtype=np.float64))[None]
    return epipolar_error(t, torch.from_numpy(np.asarray(F, dtype=np.float64)))[0, 0].numpy()


def _normalised(F: np.ndarray) -> np.ndarray:
    F = np.asarray(F, dtype=np.float64)[:3]
    n = np.linalg.norm(F)
    if not np.isfinite(n) or n == 0:
        raise DegenerateInputError("fundamental matrix: the fit returned no matrix")
    F = F / n
    return F if F[2, 2] >= 0 else -F  # one sign, so fits compare elementwise


def _fit_8point(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    if len(x1) < 8:
        raise DegenerateInputError(f"8-point algorithm: {len(x1)} correspondences, need >= 8")
    F, _ = cv2.findFundamentalMat(x1, x2, cv2.FM_8POINT)
    if F is None or F.shape != (3, 3):
        raise DegenerateInputError("8-point algorithm: OpenCV found no fundamental matrix")
    return _normalised(F)


@dataclass(frozen=True, eq=False)
class FundamentalFit:
    """Attributes:
    F: (3, 3) float64, unit Frobenius norm, x2^T F x1 = 0 (pixels).
    inliers: (H, W) bool, valid pixels with an epipolar error below ``threshold_px``.
    error_px: (H, W) float64 epipolar error of every pixel (NaN where the flow is not
        finite).
    n_points: correspondences of the last 8-point fit.
    threshold_px: the inlier threshold used.
    """

    F: np.ndarray
    inliers: np.ndarray
    error_px: np.ndarray
    n_points: int
    threshold_px: float


def fit_fundamental(
    flow: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    method: FundamentalMethod = "ransac+8point",
    ransac_threshold_px: float = 0.5,
    max_points: int = 4000,
    refit_iters: int = 2,
    seed: int = 0,
) -> FundamentalFit:
    """The fundamental matrix of a flow (module docstring, steps 1-3).

    Args:
        flow: (2, H, W) flow_2_from_1 in pixels.
        valid: (H, W) pixels to use (default all finite ones).
        method: "ransac+8point" (default), "8point" (all pixels, no RANSAC), "ransac".
        ransac_threshold_px: RANSAC's inlier distance, also the inlier threshold of the
            8-point refits, in pixels.
        max_points: correspondences per fit (a random subsample with ``seed``).
        refit_iters: 8-point refits on the inliers after RANSAC.

    Raises:
        DegenerateInputError: fewer than 8 usable correspondences, or no matrix found.
    """
    if method not in ("8point", "ransac", "ransac+8point"):
        raise ValueError(f"method must be '8point', 'ransac' or 'ransac+8point', got {method!r}")
    _, x1, x2 = flow_correspondences(flow, valid, max_points=max_points, seed=seed)
    if len(x1) < 8:
        raise DegenerateInputError(
            f"fundamental matrix: {len(x1)} valid pixel(s) with a flow, need >= 8"
        )
    if method == "8point":
        F = _fit_8point(x1, x2)
        n = len(x1)
    else:
        cv2.setRNGSeed(seed)
        F, _ = cv2.findFundamentalMat(x1, x2, cv2.FM_RANSAC, ransac_threshold_px, 0.999, 2000)
        if F is None or F.shape[0] < 3:
            raise DegenerateInputError("fundamental matrix: RANSAC found no model")
        F = _normalised(F)
        n = len(x1)
        if method == "ransac+8point":
            flat, y1, y2 = flow_correspondences(flow, valid)
            for it in range(refit_iters):
                inl = point_epipolar_error(y1, y2, F) < ransac_threshold_px
                sel = np.flatnonzero(inl)
                if len(sel) < 8:
                    break
                if len(sel) > max_points:
                    rng = np.random.default_rng(seed + 1 + it)
                    sel = np.sort(rng.choice(sel, max_points, replace=False))
                F, n = _fit_8point(y1[sel], y2[sel]), len(sel)
    err = dense_epipolar_error(flow, F)
    ok = np.isfinite(err)
    if valid is not None:
        ok &= np.asarray(valid) > 0
    return FundamentalFit(
        F=F,
        inliers=ok & (np.nan_to_num(err, nan=np.inf) < ransac_threshold_px),
        error_px=err,
        n_points=int(n),
        threshold_px=float(ransac_threshold_px),
    )


def reference_mask(error_px, *, scale_px: float = REFERENCE_SCALE_PX):
    """m_ref = 1 - tanh((e / scale_px)^2), the paper's "soft threshold" (module docstring).

    Args:
        error_px: epipolar errors in pixels, a numpy array or a torch tensor of any shape;
            NaN (no flow) gives 0 (not a reference inlier).
        scale_px: tau, the error at which m_ref = 0.24 (half-point at 0.74 tau).

    Returns:
        Same type and shape, in [0, 1]: 1 = consistent with the motion (static), 0 = not.
    """
    if not scale_px > 0:
        raise ValueError(f"scale_px must be > 0, got {scale_px}")
    if isinstance(error_px, torch.Tensor):
        e = torch.nan_to_num(error_px, nan=float("inf"), posinf=float("inf"))
        return motion_mask((e / scale_px).clamp_max(1e3).square())
    e = np.nan_to_num(np.asarray(error_px, dtype=np.float64), nan=np.inf)
    return motion_mask(torch.from_numpy(np.minimum(e / scale_px, 1e3) ** 2)).numpy()
