"""Epipolar geometry of a camera motion, in torch (differentiable) (paper Sec. IV).

Frames and units, stated once for :mod:`flowcore.camera`:

- Camera frame as KITTI's camera 2: x right, y down, z ahead (the optical axis), metres.
- Pixel (row r, column c) has continuous image coordinates (u, v) = (c, r), pixel centres at
  integers, as ``P2`` projects; ``K`` is the (3, 3) left block of ``P2`` (the images'
  scale already applied).
- A motion (R, t) is T_2_from_1 of the CAMERA: a point p1 in camera 1 coordinates lies at
  p2 = R p1 + t in camera 2 coordinates (OpenCV's ``recoverPose`` convention). Monocular
  flow fixes t up to scale only, so t is a unit vector (``t_unit``) unless said otherwise.
- Flow (B, 2, H, W) in pixels, channel 0 du (columns), channel 1 dv (rows), sampled at
  frame-1 pixels: x2 = x1 + f(x1), as DESIGN's flow.

Epipolar constraint (Hartley & Zisserman 2003, Eq. 9.12): with E = [t]_x R (Eq. 9.8) and
F = K^-T E K^-1, a static point seen at x1 in image 1 lies at x2 on the epipolar line
l2 = F x1 in image 2, x2^T F x1 = 0. The epipolar error of a flow is the distance (pixels)
of x1 + f from that line, the residual the motion term and the masks use.

Motion flow (paper Sec. III-B and IV): a motion without depth does not fix where x1 goes,
only the line it goes to, so "the motion flow implied by the motion" is taken as the
projection of the flow's endpoint onto the epipolar line (the closest flow the motion
allows): f_motion(x1) = P_l2(x1 + f(x1)) - x1. The motion residual r_motion = f_motion - f
is then the perpendicular from x1 + f to the line, |r_motion| = the epipolar error.

The five motion parameters of the backend (paper Sec. IV: roll, pitch, yaw of the camera
and pitch, yaw of the unit translation vector) are, in radians:

- rotation R = Ry(yaw) Rx(pitch) Rz(roll): yaw about the camera's y (down) axis, pitch
  about x (right), roll about the optical axis z;
- direction of travel u = (cos(pt) sin(yt), -sin(pt), cos(pt) cos(yt)) of camera 2's
  centre in camera 1's frame (pt: pitch up, yt: yaw to the right), so all five at zero is
  "straight ahead, no rotation", the typical driving motion; t_unit = -R u, the
  translation of T_2_from_1 (a camera driving forward sees the world come towards it).
"""

from __future__ import annotations

import torch

Tensor = torch.Tensor


def _check_mat(m: Tensor, name: str, shape: tuple[int, ...]) -> None:
    if m.shape[-len(shape) :] != shape:
        raise ValueError(
            f"{name} must be (..., {', '.join(map(str, shape))}), got {tuple(m.shape)}"
        )


def skew(t: Tensor) -> Tensor:
    """[t]_x: (..., 3) -> (..., 3, 3) with [t]_x v = t x v."""
    _check_mat(t, "t", (3,))
    z = torch.zeros_like(t[..., 0])
    x, y, w = t[..., 0], t[..., 1], t[..., 2]
    return torch.stack(
        [
            torch.stack([z, -w, y], -1),
            torch.stack([w, z, -x], -1),
            torch.stack([-y, x, z], -1),
        ],
        -2,
    )


def _rx(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack(
        [torch.stack([o, z, z], -1), torch.stack([z, c, -s], -1), torch.stack([z, s, c], -1)], -2
    )


def _ry(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack(
        [torch.stack([c, z, s], -1), torch.stack([z, o, z], -1), torch.stack([-s, z, c], -1)], -2
    )


def _rz(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack(
        [torch.stack([c, -s, z], -1), torch.stack([s, c, z], -1), torch.stack([z, z, o], -1)], -2
    )


def rotation_from_angles(roll: Tensor, pitch: Tensor, yaw: Tensor) -> Tensor:
    """R = Ry(yaw) Rx(pitch) Rz(roll), (...,) radians each -> (..., 3, 3)."""
    return _ry(yaw) @ _rx(pitch) @ _rz(roll)


def direction_from_angles(pitch: Tensor, yaw: Tensor) -> Tensor:
    """Unit direction u = (cos p sin y, -sin p, cos p cos y), (...,) radians -> (..., 3)."""
    cp = torch.cos(pitch)
    return torch.stack([cp * torch.sin(yaw), -torch.sin(pitch), cp * torch.cos(yaw)], -1)


def motion_from_params(params: Tensor) -> tuple[Tensor, Tensor]:
    """(B, 5) [roll, pitch, yaw, t_pitch, t_yaw] rad -> R (B, 3, 3), t_unit (B, 3) of
    T_2_from_1 (module docstring: t_unit = -R u, u the direction of travel)."""
    if params.ndim != 2 or params.shape[1] != 5:
        raise ValueError(f"params must be (B, 5), got {tuple(params.shape)}")
    R = rotation_from_angles(params[:, 0], params[:, 1], params[:, 2])
    u = direction_from_angles(params[:, 3], params[:, 4])
    return R, -(R @ u.unsqueeze(-1)).squeeze(-1)


def params_from_motion(R: Tensor, t: Tensor) -> Tensor:
    """Inverse of :func:`motion_from_params`: R (B, 3, 3), t (B, 3) (any length > 0) ->
    (B, 5) radians, roll and yaw in (-pi, pi], pitches in [-pi/2, pi/2]."""
    _check_mat(R, "R", (3, 3))
    _check_mat(t, "t", (3,))
    pitch = torch.asin((-R[..., 1, 2]).clamp(-1.0, 1.0))
    yaw = torch.atan2(R[..., 0, 2], R[..., 2, 2])
    roll = torch.atan2(R[..., 1, 0], R[..., 1, 1])
    u = -(R.transpose(-1, -2) @ t.unsqueeze(-1)).squeeze(-1)
    u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    t_pitch = torch.asin((-u[..., 1]).clamp(-1.0, 1.0))
    t_yaw = torch.atan2(u[..., 0], u[..., 2])
    return torch.stack([roll, pitch, yaw, t_pitch, t_yaw], -1)


def essential_from_motion(R: Tensor, t: Tensor) -> Tensor:
    """E = [t]_x R (H&Z Eq. 9.8): (..., 3, 3), (..., 3) -> (..., 3, 3); x2n^T E x1n = 0 for
    normalised coordinates xn = K^-1 x of a static point."""
    _check_mat(R, "R", (3, 3))
    return skew(t) @ R


def fundamental_from_motion(K: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """F = K^-T [t]_x R K^-1 for one camera K (..., 3, 3) used in both frames; scaled to
    unit Frobenius norm (F is defined up to scale; the epipolar error is scale-free).

    Args:
        K: (3, 3) or (B, 3, 3) intrinsics in pixels.
        R: (B, 3, 3), t: (B, 3) T_2_from_1 of the camera (t of any length > 0).

    Returns:
        (B, 3, 3) with x2^T F x1 = 0 for a static point (pixels).
    """
    _check_mat(K, "K", (3, 3))
    Kinv = torch.linalg.inv(K.to(R.dtype))
    F = Kinv.transpose(-1, -2) @ essential_from_motion(R, t) @ Kinv
    return F / F.flatten(-2).norm(dim=-1).clamp_min(1e-30)[..., None, None]


def pixel_grid(h: int, w: int, *, like: Tensor) -> Tensor:
    """(1, 2, h, w) pixel centres: channel 0 u (column), channel 1 v (row)."""
    v, u = torch.meshgrid(
        torch.arange(h, device=like.device, dtype=like.dtype),
        torch.arange(w, device=like.device, dtype=like.dtype),
        indexing="ij",
    )
    return torch.stack([u, v]).unsqueeze(0)


def _check_flow_F(flow: Tensor, F: Tensor) -> None:
    if flow.ndim != 4 or flow.shape[1] != 2:
        raise ValueError(f"flow must be (B, 2, H, W), got {tuple(flow.shape)}")
    if F.shape[-2:] != (3, 3) or (F.ndim == 3 and F.shape[0] not in (1, flow.shape[0])):
        raise ValueError(
            f"F must be (3, 3) or (B, 3, 3) with B = {flow.shape[0]}, got {tuple(F.shape)}"
        )


def epipolar_lines(F: Tensor, h: int, w: int) -> Tensor:
    """l2 = F x1 for every frame-1 pixel: F (B, 3, 3) -> (B, 3, h, w), lines (a, b, c) of
    image 2 with a u + b v + c = 0, normalised to a^2 + b^2 = 1 (so x^T l is a signed
    distance in pixels)."""
    if F.ndim == 2:
        F = F.unsqueeze(0)
    x1 = pixel_grid(h, w, like=F)
    x1h = torch.cat([x1, torch.ones_like(x1[:, :1])], 1).flatten(2)  # (1, 3, h w)
    lines = (F @ x1h).view(F.shape[0], 3, h, w)
    # clamp before the root: sqrt'(0) is infinite, and a line through the epipole (the
    # pixel at the focus of expansion) would send NaN gradients into F
    norm = lines[:, :2].square().sum(1, keepdim=True).clamp_min(1e-24).sqrt()
    return lines / norm


def epipolar_residual(flow: Tensor, F: Tensor) -> Tensor:
    """Signed distance (pixels) of x1 + f(x1) from the epipolar line F x1.

    Args:
        flow: (B, 2, H, W) flow_2_from_1 in pixels.
        F: (3, 3) or (B, 3, 3) fundamental matrix, x2^T F x1 = 0 (pixels).

    Returns:
        (B, 1, H, W), positive on the side the line's normal (a, b) points to. NaN where
        the flow is NaN.
    """
    _check_flow_F(flow, F)
    b, _, h, w = flow.shape
    lines = epipolar_lines(F.to(flow.dtype), h, w)
    x2 = pixel_grid(h, w, like=flow) + flow
    return (lines[:, :2] * x2).sum(1, keepdim=True) + lines[:, 2:]


def epipolar_error(flow: Tensor, F: Tensor) -> Tensor:
    """|epipolar residual|: (B, 2, H, W) px, F (B, 3, 3) -> (B, 1, H, W) px (see
    :func:`epipolar_residual`)."""
    return epipolar_residual(flow, F).abs()


def epipolar_motion_flow(flow: Tensor, F: Tensor) -> Tensor:
    """f_motion (module docstring): x1 + f projected onto the line F x1, minus x1.

    Args:
        flow: (B, 2, H, W) flow_2_from_1 in pixels (the frontend's estimate f_hat).
        F: (3, 3) or (B, 3, 3) fundamental matrix of the motion.

    Returns:
        (B, 2, H, W) pixels; ``f_motion - flow`` is the motion residual r_motion, of norm
        :func:`epipolar_error`. Differentiable in flow and F.
    """
    _check_flow_F(flow, F)
    b, _, h, w = flow.shape
    lines = epipolar_lines(F.to(flow.dtype), h, w)
    d = (lines[:, :2] * (pixel_grid(h, w, like=flow) + flow)).sum(1, keepdim=True) + lines[:, 2:]
    return flow - d * lines[:, :2]
