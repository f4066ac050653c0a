"""Weighted rigid fit and motion flow: known SE(2) motions recovered exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from flowcore.errors import DegenerateInputError
from flowcore.grid.spec import GridSpec
from flowcore.losses import (
    fit_rigid_2d,
    fit_rigid_2d_numpy,
    fit_rigid_from_flow,
    motion_flow_cells,
    rigid_to_matrix,
    upsample_flow,
)

SPEC = GridSpec(extent_m=9.6, cell_m=0.15)  # 64 x 64


def _se2(yaw_deg, tx, ty, dtype=torch.float64):
    a = math.radians(yaw_deg)
    R = torch.tensor([[[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]], dtype=dtype)
    return R, torch.tensor([[tx, ty]], dtype=dtype)


def test_identity_motion_is_zero_flow():
    R, t = _se2(0.0, 0.0, 0.0)
    assert torch.equal(
        motion_flow_cells(R, t, SPEC), torch.zeros(1, 2, 64, 64, dtype=torch.float64)
    )


def test_motion_flow_follows_the_grid_convention():
    # one cell forward (+x) is one row up; one cell left (+y) is one column left
    R, t = _se2(0.0, 0.15, 0.15)
    f = motion_flow_cells(R, t, SPEC)
    torch.testing.assert_close(f[0, 0], torch.full((64, 64), -1.0, dtype=torch.float64))
    torch.testing.assert_close(f[0, 1], torch.full((64, 64), -1.0, dtype=torch.float64))
    # a counter-clockwise yaw moves a point ahead of the sensor to the left (smaller column)
    R, t = _se2(5.0, 0.0, 0.0)
    f = motion_flow_cells(R, t, SPEC)
    assert f[0, 0, 2, 32] < 0 and abs(float(f[0, 0, 32, 32])) < 0.1


def test_known_se2_recovered_exactly_and_outliers_with_zero_weight_ignored():
    R, t = _se2(3.0, 0.7, -0.4)
    flow = motion_flow_cells(R, t, SPEC)
    weights = torch.rand(1, 1, 64, 64, dtype=torch.float64)
    R_hat, t_hat = fit_rigid_from_flow(flow, weights, SPEC)
    torch.testing.assert_close(R_hat, R, rtol=0, atol=1e-12)
    torch.testing.assert_close(t_hat, t, rtol=0, atol=1e-12)
    outliers = torch.rand(1, 1, 64, 64) < 0.2
    bad = torch.where(outliers, flow + 10 * torch.randn_like(flow), flow)
    R_o, t_o = fit_rigid_from_flow(bad, weights * (~outliers), SPEC)
    torch.testing.assert_close(R_o, R, rtol=0, atol=1e-12)
    torch.testing.assert_close(t_o, t, rtol=0, atol=1e-12)
    # with their weight they do move it: the test above is not vacuous
    R_w, _ = fit_rigid_from_flow(bad, weights, SPEC)
    assert (R_w - R).abs().max() > 1e-4


def test_float32_recovery_close():
    R, t = _se2(-4.0, 2.5, 1.0, dtype=torch.float32)
    flow = motion_flow_cells(R, t, SPEC)
    R_hat, t_hat = fit_rigid_from_flow(flow, torch.ones(1, 1, 64, 64), SPEC)
    torch.testing.assert_close(R_hat, R, rtol=0, atol=1e-5)
    torch.testing.assert_close(t_hat, t, rtol=0, atol=1e-4)


@settings(max_examples=30, deadline=None)
@given(
    yaw=st.floats(-10.0, 10.0),
    tx=st.floats(-3.5, 3.5),
    ty=st.floats(-3.5, 3.5),
)
def test_fit_inverts_motion_flow(yaw, tx, ty):
    R, t = _se2(yaw, tx, ty)
    R_hat, t_hat = fit_rigid_from_flow(
        motion_flow_cells(R, t, SPEC), torch.ones(1, 1, 64, 64, dtype=torch.float64), SPEC
    )
    torch.testing.assert_close(R_hat, R, rtol=0, atol=1e-10)
    torch.testing.assert_close(t_hat, t, rtol=0, atol=1e-10)


def test_coarse_level_motion_flow_matches_area_average():
    R, t = _se2(4.0, 1.0, -2.0)
    full = motion_flow_cells(R, t, SPEC)
    coarse = motion_flow_cells(R, t, SPEC, 16, 16)
    # an affine field averaged over a 4x4 block is its value at the block centre
    torch.testing.assert_close(coarse, F.avg_pool2d(full, 4), rtol=0, atol=1e-10)
    # and the fit on the coarse samples recovers the same motion
    R_hat, t_hat = fit_rigid_from_flow(coarse, torch.ones(1, 1, 16, 16, dtype=torch.float64), SPEC)
    torch.testing.assert_close(R_hat, R, rtol=0, atol=1e-10)
    torch.testing.assert_close(t_hat, t, rtol=0, atol=1e-10)


def test_coarse_samples_sit_where_bilinear_upsampling_puts_them():
    # a level that does not divide the grid: up-sampling its motion flow (exact for an
    # affine field between samples) must give the full-resolution motion flow
    R, t = _se2(-6.0, 0.5, 1.5)
    up = upsample_flow(motion_flow_cells(R, t, SPEC, 13, 13), (64, 64))
    full = motion_flow_cells(R, t, SPEC)
    inner = slice(3, 61)  # between the outermost coarse centres (at 1.96 and 61.04)
    torch.testing.assert_close(up[..., inner, inner], full[..., inner, inner], rtol=0, atol=1e-10)


def test_batch_elements_are_independent():
    R1, t1 = _se2(2.0, 0.5, 0.0)
    R2, t2 = _se2(-1.0, 0.0, 1.5)
    R, t = torch.cat([R1, R2]), torch.cat([t1, t2])
    R_hat, t_hat = fit_rigid_from_flow(
        motion_flow_cells(R, t, SPEC), torch.ones(2, 1, 64, 64, dtype=torch.float64), SPEC
    )
    torch.testing.assert_close(R_hat, R, rtol=0, atol=1e-12)
    torch.testing.assert_close(t_hat, t, rtol=0, atol=1e-12)


def test_all_zero_weights_give_identity_with_finite_gradients():
    flow = torch.randn(2, 2, 64, 64, dtype=torch.float64, requires_grad=True)
    R, t = fit_rigid_from_flow(flow, torch.zeros(2, 1, 64, 64, dtype=torch.float64), SPEC)
    torch.testing.assert_close(R, torch.eye(2, dtype=torch.float64).expand(2, 2, 2))
    torch.testing.assert_close(t, torch.zeros(2, 2, dtype=torch.float64))
    (R.sum() + t.sum() + motion_flow_cells(R, t, SPEC).sum()).backward()
    assert torch.isfinite(flow.grad).all()


def test_single_point_gives_translation_only_with_finite_gradients():
    p1 = torch.tensor([[[1.0, 2.0], [5.0, 5.0]]], dtype=torch.float64, requires_grad=True)
    p2 = torch.tensor([[[1.5, 1.0], [0.0, 0.0]]], dtype=torch.float64, requires_grad=True)
    w = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    R, t = fit_rigid_2d(p1, p2, w)
    torch.testing.assert_close(R[0], torch.eye(2, dtype=torch.float64))
    torch.testing.assert_close(t[0], torch.tensor([0.5, -1.0], dtype=torch.float64))
    (R.sum() + t.sum()).backward()
    assert torch.isfinite(p1.grad).all() and torch.isfinite(p2.grad).all()


def test_gradient_flows_through_the_fit():
    R0, t0 = _se2(2.0, 0.3, 0.1)
    flow = motion_flow_cells(R0, t0, SPEC).requires_grad_()
    R, t = fit_rigid_from_flow(flow, torch.ones(1, 1, 64, 64, dtype=torch.float64), SPEC)
    (torch.atan2(R[:, 1, 0], R[:, 0, 0]).sum() + t.sum()).backward()
    assert torch.isfinite(flow.grad).all() and flow.grad.abs().sum() > 0


def test_numpy_variant_and_its_errors():
    rng = np.random.default_rng(0)
    p1 = rng.normal(size=(50, 2))
    a = math.radians(7.0)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    p2 = p1 @ R.T + np.array([1.0, -2.0])
    R_hat, t_hat = fit_rigid_2d_numpy(p1, p2)
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, [1.0, -2.0], atol=1e-12)
    with pytest.raises(DegenerateInputError, match="positive weight"):
        fit_rigid_2d_numpy(p1, p2, np.zeros(50))
    with pytest.raises(DegenerateInputError, match="rotation"):
        fit_rigid_2d_numpy(np.ones((3, 2)), np.ones((3, 2)))
    with pytest.raises(ValueError, match=r"\(50, 3\)"):
        fit_rigid_2d_numpy(np.zeros((50, 3)), np.zeros((50, 3)))


def test_rigid_to_matrix():
    R, t = _se2(30.0, 1.0, 2.0)
    T = rigid_to_matrix(R, t)
    p = torch.tensor([3.0, -1.0, 1.0], dtype=torch.float64)
    torch.testing.assert_close(T[0] @ p, torch.cat([R[0] @ p[:2] + t[0], p.new_ones(1)]))


def test_level_size_checked():
    R, t = _se2(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="level size"):
        motion_flow_cells(R, t, SPEC, 65, 64)
    with pytest.raises(ValueError, match="weights"):
        fit_rigid_from_flow(torch.zeros(1, 2, 64, 64), torch.zeros(1, 64, 64), SPEC)
