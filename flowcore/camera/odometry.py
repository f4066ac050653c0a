"""Camera odometry from a masked flow: the five-point algorithm and a reference scale.

The paper (Sec. IV, Fig. 7) estimates odometry "based on the motion masks and the
five-point algorithm (Nister 2004)". Here:

1. correspondences x1 -> x1 + f of the pixels the mask keeps (static pixels), subsampled
   to ``max_points`` with a fixed seed;
2. ``cv2.findEssentialMat`` (Nister's five-point solver inside RANSAC, inlier distance
   ``ransac_threshold_px`` = 0.1 px to the epipolar line) and ``cv2.recoverPose`` (the one
   of the four decompositions of E that puts the points in front of both cameras): R and
   a unit t of T_2_from_1 of the camera (p2 = R p1 + t, the frame conventions of
   :mod:`flowcore.camera.geometry`). The tight RANSAC distance is measured
   (docs/camera_pipeline.md): at 0.5 px a slightly wrong E that also explains a large
   crossing car can collect more support than the true one (twin 09 frame 651: 8 deg off
   even on the ground-truth flow), at 0.1 px the hypothesis is scored on the precisely
   tracked static texture (DIS: median translation-direction error 0.60 -> 0.39 deg with
   step 3, over 25 frames);
3. with ``refine`` (default), a robust least-squares refinement of the five motion
   parameters (:func:`flowcore.camera.geometry.motion_from_params`) over the pixels within
   ``refine_threshold_px`` (default ``threshold_px``, 0.5 px) of the RANSAC model
   (subsampled), minimising the epipolar distance under a soft-L1 loss of that scale:
   RANSAC's E comes from five points, so flow noise on those five directly sets its error;
4. scale (monocular flow has none): ``|t|`` is taken from a reference translation norm,
   "as the paper does" (monocular KITTI odometry is scaled by the reference; the paper
   does not say from what). :func:`reference_translation_norm` gives the norm of the
   camera's translation under a reference lidar motion (ground truth on the twin, any
   other odometry elsewhere).

Degenerate input: with the ego standing still (no parallax) E is not defined; the fit then
returns some R (usually right) and an arbitrary t. :attr:`EssentialFit.parallax_px`, the
median flow left after removing the estimated rotation (the part the translation
explains), flags it: below ~0.5 px the direction of t is not observable.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from scipy.optimize import least_squares

from flowcore.camera.fundamental import flow_correspondences, point_epipolar_error
from flowcore.camera.geometry import motion_from_params, params_from_motion
from flowcore.conventions import invert_se3
from flowcore.errors import DegenerateInputError


@dataclass(frozen=True, eq=False)
class EssentialFit:
    """A calibrated two-view motion of a set of pixels.

    Attributes:
        R: (3, 3) float64, t_unit: (3,) float64 unit vector; T_2_from_1 of the camera.
        E: (3, 3) [t]_x R; F: (3, 3) K^-T E K^-1 (unit Frobenius norm).
        inliers: (H, W) bool, pixels of the given set with an epipolar error below
            ``threshold_px`` under F.
        n_points: correspondences the fit used (after subsampling).
        parallax_px: median |x2 - K R K^-1 x1| over the inliers (the translation's share
            of the flow); small = t unobservable.
        threshold_px: the inlier distance.
    """

    R: np.ndarray
    t_unit: np.ndarray
    E: np.ndarray
    F: np.ndarray
    inliers: np.ndarray
    n_points: int
    parallax_px: float
    threshold_px: float

    @property
    def T_2_from_1(self) -> np.ndarray:
        """(4, 4) with the unit translation (scale it with :func:`scaled_transform`)."""
        return _se3(self.R, self.t_unit)


def _se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]], dtype=np.float64)


def fundamental_np(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """F = K^-T [t]_x R K^-1 (3, 3) float64, unit Frobenius norm (numpy)."""
    Kinv = np.linalg.inv(np.asarray(K, dtype=np.float64))
    F = Kinv.T @ _skew(np.asarray(t, dtype=np.float64)) @ np.asarray(R, dtype=np.float64) @ Kinv
    return F / max(np.linalg.norm(F), 1e-30)


def _motion(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R, t = motion_from_params(torch.from_numpy(np.asarray(p, dtype=np.float64))[None])
    return R[0].numpy(), t[0].numpy()


def _refine(R, t, K, x1, x2, threshold_px) -> tuple[np.ndarray, np.ndarray]:
    p0 = params_from_motion(torch.from_numpy(R)[None], torch.from_numpy(t)[None])[0].numpy()

    def residual(p):
        Rp, tp = _motion(p)
        return point_epipolar_error(x1, x2, fundamental_np(K, Rp, tp))

    sol = least_squares(residual, p0, loss="soft_l1", f_scale=threshold_px, x_scale=1e-2)
    return _motion(sol.x) if sol.success else (R, t)


def _parallax(R, K, x1, x2) -> float:
    H = K @ R @ np.linalg.inv(K)  # the infinite homography: where points at infinity go
    x1h = np.concatenate([x1, np.ones((len(x1), 1))], 1) @ H.T
    rot = x1h[:, :2] / x1h[:, 2:]
    return float(np.median(np.linalg.norm(x2 - rot, axis=1))) if len(x1) else 0.0


def five_point_motion(
    flow: np.ndarray,
    K: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    threshold_px: float = 0.5,
    ransac_threshold_px: float | None = 0.1,
    max_points: int = 4000,
    prob: float = 0.999,
    refine: bool = True,
    refine_threshold_px: float | None = None,
    seed: int = 0,
) -> EssentialFit:
    """R and unit t of the camera from the flow of ``valid`` pixels (module docstring).

    Args:
        flow: (2, H, W) flow_2_from_1 in pixels; K: (3, 3) intrinsics (pixels).
        valid: (H, W) bool / weights > 0, the pixels to fit (the static mask); default all.
        threshold_px: inlier distance (px) of the returned ``inliers`` and ``F``, and the
            default of ``refine_threshold_px``.
        ransac_threshold_px: RANSAC's inlier distance (px); None = ``threshold_px``.
        refine_threshold_px: pixels within this of the RANSAC model enter the refinement,
            which uses it as its loss scale; None = ``threshold_px``.
        max_points: correspondences per stage (random subsample with ``seed``).
        prob: RANSAC confidence.
        refine: least-squares refinement over the inliers (step 3).

    Raises:
        DegenerateInputError: fewer than 5 correspondences, or no essential matrix.
    """
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {K.shape}")
    _, x1, x2 = flow_correspondences(flow, valid, max_points=max_points, seed=seed)
    if len(x1) < 5:
        raise DegenerateInputError(f"five-point algorithm: {len(x1)} correspondence(s), need >= 5")
    if np.median(np.abs(x2 - x1).max(axis=1)) < 1e-3:
        # identical images (the ego standing still): E = [t]_x R with t = 0 is no motion
        # OpenCV can solve for (its polynomial solver asserts)
        raise DegenerateInputError(
            "five-point algorithm: the flow is zero (no motion between the images, the ego "
            "standing still?); the epipolar geometry is undefined"
        )
    ransac_thr = threshold_px if ransac_threshold_px is None else ransac_threshold_px
    refine_thr = threshold_px if refine_threshold_px is None else refine_threshold_px
    cv2.setRNGSeed(seed)
    try:
        E, inl = cv2.findEssentialMat(x1, x2, K, method=cv2.RANSAC, prob=prob, threshold=ransac_thr)
        if E is None or E.shape[0] < 3:
            raise DegenerateInputError("five-point algorithm: RANSAC found no essential matrix")
        # several solutions come stacked as (3k, 3); RANSAC's mask belongs to the first
        _, R, t, _ = cv2.recoverPose(E[:3], x1, x2, K, mask=inl.copy())
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1]
        raise DegenerateInputError(f"five-point algorithm: OpenCV failed ({msg})") from None
    R, t = R.astype(np.float64), t.ravel().astype(np.float64)
    if refine:
        F = fundamental_np(K, R, t)
        _, y1, y2 = flow_correspondences(flow, valid)
        sel = np.flatnonzero(point_epipolar_error(y1, y2, F) < refine_thr)
        if len(sel) > max_points:
            sel = np.sort(np.random.default_rng(seed + 1).choice(sel, max_points, replace=False))
        if len(sel) >= 5:
            R, t = _refine(R, t, K, y1[sel], y2[sel], refine_thr)
    t = t / max(np.linalg.norm(t), 1e-12)
    F = fundamental_np(K, R, t)
    flat, y1, y2 = flow_correspondences(flow, valid)
    err = point_epipolar_error(y1, y2, F)
    h, w = np.asarray(flow).shape[1:]
    inliers = np.zeros(h * w, bool)
    inliers[flat[err < threshold_px]] = True
    in_pts = err < threshold_px
    return EssentialFit(
        R=R,
        t_unit=t,
        E=_skew(t) @ R,
        F=F,
        inliers=inliers.reshape(h, w),
        n_points=int(len(x1)),
        parallax_px=_parallax(R, K, y1[in_pts], y2[in_pts]),
        threshold_px=float(threshold_px),
    )


def reference_translation_norm(T_lidar_2_from_1: np.ndarray, T_cam_from_lidar: np.ndarray) -> float:
    """|t| (m) of the camera's T_2_from_1 under a reference lidar motion (4, 4)."""
    T_cam = camera_motion_from_lidar(T_lidar_2_from_1, T_cam_from_lidar)
    return float(np.linalg.norm(T_cam[:3, 3]))


def camera_motion_from_lidar(T_lidar_2_from_1: np.ndarray, T_cam_from_lidar: np.ndarray):
    """(4, 4) T_cam_2_from_1 = T_cam_from_lidar T_lidar_2_from_1 T_lidar_from_cam."""
    T_cl = np.asarray(T_cam_from_lidar, dtype=np.float64)
    return T_cl @ np.asarray(T_lidar_2_from_1, dtype=np.float64) @ invert_se3(T_cl)


def lidar_motion_from_camera(T_cam_2_from_1: np.ndarray, T_cam_from_lidar: np.ndarray):
    """(4, 4) T_lidar_2_from_1 = T_lidar_from_cam T_cam_2_from_1 T_cam_from_lidar."""
    T_cl = np.asarray(T_cam_from_lidar, dtype=np.float64)
    return invert_se3(T_cl) @ np.asarray(T_cam_2_from_1, dtype=np.float64) @ T_cl


def scaled_transform(R: np.ndarray, t_unit: np.ndarray, norm_m: float) -> np.ndarray:
    """(4, 4) T_2_from_1 with translation ``norm_m * t_unit`` (m)."""
    if not np.isfinite(norm_m) or norm_m < 0:
        raise ValueError(f"norm_m must be finite and >= 0, got {norm_m}")
    return _se3(
        np.asarray(R, dtype=np.float64), float(norm_m) * np.asarray(t_unit, dtype=np.float64)
    )


@dataclass(frozen=True, eq=False)
class CameraOdometry:
    """Attributes:
    T_cam_2_from_1: (4, 4) camera motion, translation scaled to the reference norm (m).
    T_lidar_2_from_1: (4, 4) the same motion of the lidar frame (what KITTI poses chain).
    fit: the five-point fit.
    scale_m: the reference norm used.
    """

    T_cam_2_from_1: np.ndarray
    T_lidar_2_from_1: np.ndarray
    fit: EssentialFit
    scale_m: float


def odometry_from_flow(
    flow: np.ndarray,
    K: np.ndarray,
    T_cam_from_lidar: np.ndarray,
    *,
    reference_norm_m: float,
    static_mask: np.ndarray | None = None,
    **fit_options,
) -> CameraOdometry:
    """T_2_from_1 in the camera and in the lidar frame from a flow (module docstring).

    Args:
        flow: (2, H, W) flow_2_from_1 in pixels.
        K: (3, 3) intrinsics; T_cam_from_lidar: (4, 4) (``Frame.T_cam2_from_lidar``).
        reference_norm_m: |t| of the camera motion (:func:`reference_translation_norm`).
        static_mask: (H, W) the pixels to fit (a motion mask, 1 = static); default all.
        fit_options: passed to :func:`five_point_motion`.
    """
    fit = five_point_motion(flow, K, static_mask, **fit_options)
    T_cam = scaled_transform(fit.R, fit.t_unit, reference_norm_m)
    return CameraOdometry(
        T_cam_2_from_1=T_cam,
        T_lidar_2_from_1=lidar_motion_from_camera(T_cam, T_cam_from_lidar),
        fit=fit,
        scale_m=float(reference_norm_m),
    )


def rotation_error_deg(R_est: np.ndarray, R_ref: np.ndarray) -> float:
    """Angle (deg) of R_est^T R_ref."""
    c = (np.trace(np.asarray(R_est).T @ np.asarray(R_ref)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def direction_error_deg(t_est: np.ndarray, t_ref: np.ndarray) -> float:
    """Angle (deg) between two translation directions (nan if either is zero)."""
    a, b = np.asarray(t_est, dtype=np.float64), np.asarray(t_ref, dtype=np.float64)
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 or nb == 0:
        return float("nan")
    return float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))
