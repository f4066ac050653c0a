"""Weighted least-squares rigid fit in the lidar x-y plane, and the motion flow it implies.

The paper (Sec. V-A, "Transformation Estimation") fits the ego motion to the estimated
flow with the weighted least squares of Marx (2017). In 2D the problem

    min_{R, t}  sum_i w_i |R p1_i + t - p2_i|^2,     R in SO(2)

has the closed form of Kabsch-Umeyama: with weighted centroids c1, c2 and centred points
q1 = p1 - c1, q2 = p2 - c2, the angle is

    theta = atan2(sum_i w_i (q1_i x q2_i), sum_i w_i (q1_i . q2_i))

and t = c2 - R c1. A 2D angle cannot encode a reflection, so no determinant correction is
needed. All of it is differentiable torch; the points are metric (x, y) in the lidar frame,
so (R, t) estimates T_2_from_1 (rotation part and translation in metres).

Degenerate input: a batch element whose weights are all zero gets the identity; one whose
weighted points all coincide (e.g. a single point) gets R = I and t = c2 - c1. Both keep
gradients finite (no NaN): the atan2 is evaluated on safe arguments there (double where).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from flowcore.errors import DegenerateInputError
from flowcore.grid.spec import GridSpec, flow_cells_to_metres, flow_metres_to_cells


def _check_points(points_1: torch.Tensor, points_2: torch.Tensor, weights: torch.Tensor) -> None:
    if points_1.ndim != 3 or points_1.shape[-1] != 2 or points_1.shape != points_2.shape:
        raise ValueError(
            f"points must both be (B, N, 2); got {tuple(points_1.shape)} and {tuple(points_2.shape)}"
        )
    if weights.shape != points_1.shape[:2]:
        raise ValueError(
            f"weights must be (B, N) = {tuple(points_1.shape[:2])}, got {tuple(weights.shape)}"
        )


def _fit_rigid_2d_cf(
    p1: torch.Tensor, p2: torch.Tensor, weights: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The closed form on channels-first points p1, p2 (B, 2, N) (or (1, 2, N) for p1) and
    weights (B, N); returns (R (B,2,2), t (B,2), has_weight (B,), rotation_defined (B,)).

    Channels first because that is the flow's layout: no transposed copies of (B, H*W).
    """
    w = weights.to(p2.dtype).clamp_min(0.0)
    # Normalise by the largest weight: the solution is scale-invariant in w, and this keeps
    # sums of tiny weights (e.g. reweighting by 1 - tanh of large residuals) representable.
    w_max = w.amax(dim=1, keepdim=True)
    has = w_max > 0
    w = w / torch.where(has, w_max, torch.ones_like(w_max))
    w_sum = torch.where(has, w.sum(1, keepdim=True), torch.ones_like(w_max))  # >= 1 where has
    w = (w / w_sum).unsqueeze(1)  # (B, 1, N), sums to 1 (or 0)
    c1 = (w * p1).sum(-1, keepdim=True)  # (B, 2, 1)
    c2 = (w * p2).sum(-1, keepdim=True)
    q1 = p1 - c1
    q2 = p2 - c2
    wq1 = w * q1
    cos_part = (wq1 * q2).sum((1, 2))
    sin_part = (wq1[:, 0] * q2[:, 1] - wq1[:, 1] * q2[:, 0]).sum(-1)
    spread = (wq1 * q1).sum((1, 2)) + (w * q2.square()).sum((1, 2))
    fin = torch.finfo(p2.dtype)
    norm_sq = sin_part.square() + cos_part.square()
    # The angle is defined when the cross-covariance is not (numerically) zero relative to
    # the spread of the points; otherwise fall back to theta = 0 with safe atan2 inputs so
    # that the backward pass sees no 0/0 (the "double where").
    rot_ok = has.squeeze(1) & (norm_sq > (fin.eps * spread).square() + fin.tiny)
    s = torch.where(rot_ok, sin_part, torch.zeros_like(sin_part))
    c = torch.where(rot_ok, cos_part, torch.ones_like(cos_part))
    theta = torch.atan2(s, c)
    ct, st = torch.cos(theta), torch.sin(theta)
    R = torch.stack([torch.stack([ct, -st], -1), torch.stack([st, ct], -1)], -2)
    t = (c2 - R @ c1).squeeze(-1)
    return R, t, has.squeeze(1), rot_ok


def _fit_rigid_2d(points_1: torch.Tensor, points_2: torch.Tensor, weights: torch.Tensor):
    _check_points(points_1, points_2, weights)
    return _fit_rigid_2d_cf(points_1.transpose(1, 2), points_2.transpose(1, 2), weights)


def fit_rigid_2d(
    points_1: torch.Tensor, points_2: torch.Tensor, weights: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Weighted least-squares (R, t) with R p1 + t ~ p2 (Marx 2017; Kabsch-Umeyama in 2D).

    Args:
        points_1: (B, N, 2) metric points in frame 1.
        points_2: (B, N, 2) their correspondences in frame 2.
        weights: (B, N) non-negative weights (negative ones count as zero).

    Returns:
        R (B, 2, 2) rotation, t (B, 2) translation, same dtype and device as the points.
        All-zero weights give the identity; coincident weighted points give R = I (see the
        module docstring). Gradients are finite in both cases.
    """
    R, t, _, _ = _fit_rigid_2d(points_1, points_2, weights)
    return R, t


def fit_rigid_2d_numpy(
    points_1: np.ndarray, points_2: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Strict float64 numpy variant of :func:`fit_rigid_2d` for (N, 2) points, (N,) weights.

    Returns R (2, 2), t (2,). Raises :class:`DegenerateInputError` where the differentiable
    version silently returns a fallback: no positive weight, or no spread to fix a rotation.
    """
    p1 = np.asarray(points_1, dtype=np.float64)
    p2 = np.asarray(points_2, dtype=np.float64)
    w = np.ones(len(p1)) if weights is None else np.asarray(weights, dtype=np.float64)
    if p1.ndim != 2 or p1.shape[-1] != 2 or p1.shape != p2.shape or w.shape != p1.shape[:1]:
        raise ValueError(
            f"expected (N,2), (N,2), (N,) inputs; got {p1.shape}, {p2.shape}, {w.shape}"
        )
    if not (np.all(np.isfinite(p1)) and np.all(np.isfinite(p2)) and np.all(np.isfinite(w))):
        raise DegenerateInputError("rigid fit: non-finite points or weights")
    R, t, has, rot_ok = _fit_rigid_2d(
        torch.from_numpy(p1)[None], torch.from_numpy(p2)[None], torch.from_numpy(w)[None]
    )
    if not bool(has[0]):
        raise DegenerateInputError("rigid fit: no point has a positive weight")
    if not bool(rot_ok[0]):
        raise DegenerateInputError(
            "rigid fit: the weighted points do not fix a rotation (all coincide)"
        )
    return R[0].numpy(), t[0].numpy()


@lru_cache(maxsize=32)
def _centres_xy_np(spec: GridSpec, h: int, w: int) -> np.ndarray:
    """(h*w, 2) metric x, y of the centres of an (h, w) sampling of the spec's grid.

    For (h, w) = spec.shape these are the cell centres. A coarser (h, w) (a pyramid level)
    covers the same extent: its cell i has its centre at full-grid coordinate
    (i + 0.5) * size / h - 0.5, the convention of bilinear up-sampling with
    align_corners=False. The metric conversion is GridSpec's own.
    """
    n = spec.size
    cols = (np.arange(w) + 0.5) * (n / w) - 0.5
    rows = (np.arange(h) + 0.5) * (n / h) - 0.5
    r, c = np.meshgrid(rows, cols, indexing="ij")
    colrow = np.stack([c, r], axis=-1).reshape(-1, 2)
    return spec.colrow_to_xy(colrow)


def centres_xy(spec: GridSpec, h: int, w: int, *, device=None, dtype=torch.float32) -> torch.Tensor:
    """(h*w, 2) metric x, y (lidar frame) of the sample centres of an (h, w) level, row-major."""
    return _centres_cf(
        spec, h, w, torch.device(device) if device is not None else torch.device("cpu"), dtype
    ).T


@lru_cache(maxsize=64)
def _centres_cf(
    spec: GridSpec, h: int, w: int, device: torch.device, dtype: torch.dtype
) -> torch.Tensor:
    """(2, h*w) centres, cached per device and dtype (the losses ask for them every step).

    Built outside inference mode even when first asked for inside it (the app's pipeline):
    a cached inference tensor could not be saved for backward by a later training step.
    """
    with torch.inference_mode(False):
        return torch.as_tensor(_centres_xy_np(spec, h, w).T.copy(), device=device, dtype=dtype)


def _check_level(spec: GridSpec, h: int, w: int) -> None:
    n = spec.size
    if h < 1 or w < 1 or h > n or w > n:
        raise ValueError(f"level size ({h}, {w}) must lie in [1, {n}] for a {n} x {n} grid")


def fit_rigid_from_flow(
    flow_2_from_1: torch.Tensor, weights: torch.Tensor, spec: GridSpec
) -> tuple[torch.Tensor, torch.Tensor]:
    """Estimate T_2_from_1 (metric R, t) from a flow field by :func:`fit_rigid_2d`.

    Each cell centre x1 (metres, via ``spec``) is paired with x1 + f(x1) (the flow converted
    by :func:`flow_cells_to_metres`).

    Args:
        flow_2_from_1: (B, 2, h, w) flow in cells of the full grid; (h, w) is the spec's
            shape or a coarser level of it (then its centres are as in bilinear up-sampling).
        weights: (B, 1, h, w) non-negative fit weights (e.g. occupancy).
        spec: the grid geometry.

    Returns:
        R (B, 2, 2), t (B, 2) in metres.
    """
    R, t, _, _ = _fit_rigid_from_flow(flow_2_from_1, weights, spec)
    return R, t


def _fit_rigid_from_flow(flow_2_from_1: torch.Tensor, weights: torch.Tensor, spec: GridSpec):
    if flow_2_from_1.ndim != 4 or flow_2_from_1.shape[1] != 2:
        raise ValueError(f"flow_2_from_1 must be (B, 2, h, w), got {tuple(flow_2_from_1.shape)}")
    b, _, h, w = flow_2_from_1.shape
    if weights.shape != (b, 1, h, w):
        raise ValueError(
            f"weights must be (B, 1, h, w) = {(b, 1, h, w)}, got {tuple(weights.shape)}"
        )
    _check_level(spec, h, w)
    p1 = _centres_cf(spec, h, w, flow_2_from_1.device, flow_2_from_1.dtype).unsqueeze(
        0
    )  # (1, 2, N)
    flow_m = flow_cells_to_metres(flow_2_from_1, spec.cell_m)  # (B, 2, h, w): dx, dy
    p2 = p1 + flow_m.reshape(b, 2, h * w)
    return _fit_rigid_2d_cf(p1, p2, weights.reshape(b, h * w))


def motion_flow_cells(
    R: torch.Tensor, t: torch.Tensor, spec: GridSpec, H: int | None = None, W: int | None = None
) -> torch.Tensor:
    """The motion flow f_motion(x1) = R x1 + t - x1 (paper Sec. V-A), in cells.

    Args:
        R: (B, 2, 2), t: (B, 2) metric estimate of T_2_from_1.
        spec: the grid geometry (the only place the cell <-> metre convention lives).
        H, W: the sampling (default: the spec's shape; a coarser level gives the motion
            flow at that level's centres, still in cells of the full grid).

    Returns:
        (B, 2, H, W) flow in cells (channel 0 along columns, 1 along rows).
    """
    if R.ndim != 3 or R.shape[1:] != (2, 2) or t.shape != (R.shape[0], 2):
        raise ValueError(
            f"expected R (B, 2, 2) and t (B, 2), got {tuple(R.shape)} and {tuple(t.shape)}"
        )
    h = spec.size if H is None else H
    w = spec.size if W is None else W
    _check_level(spec, h, w)
    b = R.shape[0]
    x1 = _centres_cf(spec, h, w, R.device, R.dtype)  # (2, h*w)
    eye = torch.eye(2, dtype=R.dtype, device=R.device)
    # R x1 + t - x1 = (R - I) x1 + t: no (B, 2, N) copy of x1 needed.
    flow_m = ((R - eye) @ x1 + t.unsqueeze(-1)).reshape(b, 2, h, w)  # dx, dy in metres
    return flow_metres_to_cells(flow_m, spec.cell_m)


def rigid_to_matrix(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """(B, 2, 2), (B, 2) -> (B, 3, 3) homogeneous SE(2) matrices [[R, t], [0, 0, 1]]."""
    b = R.shape[0]
    T = torch.zeros(b, 3, 3, dtype=R.dtype, device=R.device)
    T[:, :2, :2] = R
    T[:, :2, 2] = t
    T[:, 2, 2] = 1.0
    return T
