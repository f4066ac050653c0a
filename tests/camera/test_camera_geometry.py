"""Epipolar geometry on hand-built cases: exact motions, points and lines."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.camera.fundamental import dense_epipolar_error, point_epipolar_error
from flowcore.camera.geometry import (
    epipolar_error,
    epipolar_lines,
    epipolar_motion_flow,
    epipolar_residual,
    fundamental_from_motion,
    motion_from_params,
    params_from_motion,
    pixel_grid,
    rotation_from_angles,
    skew,
)
from flowcore.camera.motion import backward_fundamental
from flowcore.camera.odometry import fundamental_np

K = torch.tensor([[359.4, 0.0, 303.3], [0.0, 359.4, 92.4], [0.0, 0.0, 1.0]], dtype=torch.float64)
H, W = 48, 96


def synthetic_flow(K, R, t, depth):
    """(2, h, w) flow of a surface at ``depth`` (h, w) under p2 = R p1 + t (numpy)."""
    K = np.asarray(K)
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    p2 = np.asarray(R) @ (rays * depth.ravel()) + np.asarray(t)[:, None]
    x2 = K @ p2
    x2 = x2[:2] / x2[2]
    return (x2 - np.stack([u.ravel(), v.ravel()])).reshape(2, h, w)


def test_params_round_trip_and_zero_is_straight_ahead():
    p = torch.tensor(
        [[0.01, -0.02, 0.05, 0.03, -0.1], [0.0, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64
    )
    R, t = motion_from_params(p)
    assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(3, dtype=torch.float64).expand(2, 3, 3))
    assert torch.allclose(t.norm(dim=1), torch.ones(2, dtype=torch.float64))
    assert torch.allclose(params_from_motion(R, 3.0 * t), p, atol=1e-12)
    # zero: no rotation, the camera moves along +z, so static points come towards it
    assert torch.allclose(R[1], torch.eye(3, dtype=torch.float64))
    assert torch.allclose(t[1], torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64))
    # yaw about the camera's y axis: R = Ry(yaw)
    Ry = rotation_from_angles(torch.tensor(0.0), torch.tensor(0.0), torch.tensor(0.3))
    assert torch.allclose(Ry[0, 2], torch.sin(torch.tensor(0.3)))


def test_skew_is_the_cross_product():
    a, b = torch.randn(3, dtype=torch.float64), torch.randn(3, dtype=torch.float64)
    assert torch.allclose(skew(a) @ b, torch.linalg.cross(a, b))


def test_static_flow_lies_on_its_epipolar_lines_and_moving_flow_does_not():
    R, t = motion_from_params(torch.tensor([[0.002, 0.01, -0.03, 0.02, 0.05]], dtype=torch.float64))
    depth = 5.0 + 20.0 * np.random.default_rng(0).random((H, W))
    flow = torch.from_numpy(synthetic_flow(K, R[0], t[0] * 1.2, depth))[None]
    F = fundamental_from_motion(K, R, t)
    assert float(epipolar_error(flow, F).max()) < 1e-8
    # another motion of the same pixels: off the lines by pixels
    R2, t2 = motion_from_params(torch.tensor([[0.0, 0.0, -0.03, 0.0, 1.2]], dtype=torch.float64))
    moved = torch.from_numpy(synthetic_flow(K, R2[0], t2[0], depth))[None]
    assert float(epipolar_error(moved, F).median()) > 1.0
    # the numpy versions agree with the torch one
    e_np = dense_epipolar_error(moved[0].numpy(), F[0].numpy())
    assert np.allclose(e_np, epipolar_error(moved, F)[0, 0].numpy())
    assert np.allclose(F[0].numpy(), fundamental_np(K.numpy(), R[0].numpy(), t[0].numpy()))
    x1 = np.array([[10.0, 20.0]])
    assert np.isclose(
        point_epipolar_error(x1, x1 + moved[0, :, 20, 10].numpy(), F[0].numpy()), e_np[20, 10]
    )


def test_motion_flow_is_the_projection_onto_the_line():
    R, t = motion_from_params(torch.tensor([[0.0, 0.0, 0.02, 0.0, 0.1]], dtype=torch.float64))
    F = fundamental_from_motion(K, R, t)
    flow = torch.randn(1, 2, H, W, dtype=torch.float64) * 3.0
    fm = epipolar_motion_flow(flow, F)
    # its endpoint lies on the line, and |r_motion| is the epipolar error
    assert float(epipolar_error(fm, F).max()) < 1e-9
    r = (fm - flow).norm(dim=1, keepdim=True)
    assert torch.allclose(r, epipolar_error(flow, F))
    # r_motion is perpendicular to the line (parallel to its normal (a, b))
    lines = epipolar_lines(F, H, W)
    cross = (fm - flow)[:, 0] * lines[:, 1] - (fm - flow)[:, 1] * lines[:, 0]
    assert float(cross.abs().max()) < 1e-9
    # the signed residual changes sign across the line
    x2 = pixel_grid(H, W, like=flow) + fm
    assert float(epipolar_residual(x2 - pixel_grid(H, W, like=flow), F).abs().max()) < 1e-9


def test_backward_fundamental_is_the_transpose_of_the_inverse_motion():
    R, t = motion_from_params(torch.tensor([[0.01, 0.02, 0.03, 0.04, 0.05]], dtype=torch.float64))
    Rb, tb = R.transpose(1, 2), -(R.transpose(1, 2) @ t.unsqueeze(-1)).squeeze(-1)
    Fb = fundamental_from_motion(K, Rb, tb)
    Ft = backward_fundamental(fundamental_from_motion(K, R, t))
    sign = torch.sign((Fb * Ft).sum())
    assert torch.allclose(Fb, sign * Ft, atol=1e-12)


def test_bad_shapes_raise_value_error():
    with pytest.raises(ValueError, match="params"):
        motion_from_params(torch.zeros(5))
    with pytest.raises(ValueError, match="flow"):
        epipolar_error(torch.zeros(1, 3, 4, 4), torch.eye(3))
