"""compute_losses / analyse_pair on synthetic pairs whose answer is known by construction."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from flowcore.grid.spec import GridSpec
from flowcore.losses import (
    LossConfig,
    analyse_pair,
    backward_warp,
    compute_losses,
    motion_flow_cells,
    rho,
    second_order_residual,
)

SPEC = GridSpec(extent_m=9.6, cell_m=0.15)  # 64 x 64
N = SPEC.size
DT = torch.float64
CAR = (slice(24, 36), slice(16, 28))  # rows, cols of "a car" in frame 1


def _se2(yaw_deg, tx, ty):
    a = math.radians(yaw_deg)
    R = torch.tensor([[[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]], dtype=DT)
    return R, torch.tensor([[tx, ty]], dtype=DT)


def _smooth_grid(c=5):  # the five grid layers (LossConfig.data_layer_weights)
    return F.interpolate(
        torch.rand(1, c, 8, 8, dtype=DT), size=(N, N), mode="bicubic", align_corners=False
    )


def _static_pair(yaw=3.0, tx=0.5, ty=-0.3):
    """grid_2 = grid_1 moved rigidly by T_2_from_1; returns grids and the exact flows."""
    R, t = _se2(yaw, tx, ty)
    R_inv = R.transpose(1, 2)
    t_inv = -torch.einsum("bij,bj->bi", R_inv, t)
    f_fw = motion_flow_cells(R, t, SPEC)
    f_bw = motion_flow_cells(R_inv, t_inv, SPEC)
    g1 = _smooth_grid()
    g2 = backward_warp(g1, f_bw)  # frame-2 cell x2 shows frame-1 content at x2 + f_bw(x2)
    return g1, g2, f_fw, f_bw, R, t


def _ones():
    return torch.ones(1, 1, N, N, dtype=DT)


def test_static_pair_with_gt_flow_has_no_motion_residual():
    g1, g2, f_fw, f_bw, R, t = _static_pair()
    res = analyse_pair(
        g1, g2, f_fw, f_bw, occupancy_1=_ones(), occupancy_2=_ones(), config=LossConfig(), spec=SPEC
    )
    torch.testing.assert_close(res.R_fw, R, rtol=0, atol=1e-10)
    torch.testing.assert_close(res.t_fw, t, rtol=0, atol=1e-10)
    torch.testing.assert_close(res.R_bw, R.transpose(1, 2), rtol=0, atol=1e-10)
    assert (res.flow_fw - res.motion_flow_fw).abs().max() < 1e-9
    assert res.masks["motion_fw"].min() > 1 - 1e-9 and res.masks["motion_bw"].min() > 1 - 1e-9
    assert res.masks["spatial_fw"].min() > 1 - 1e-6
    # the exact inverse flows are visible wherever they stay in the grid
    assert torch.all(res.masks["occlusion_fw"][res.masks["border_fw"].bool()] == 1)
    # robust motion part sits at its floor rho(0) per direction
    torch.testing.assert_close(
        res.terms["motion"], 2 * rho(torch.tensor(0.0, dtype=DT)), rtol=1e-6, atol=0
    )
    # and the GT flow explains the data far better than zero flow
    zero = torch.zeros_like(f_fw)
    res0 = analyse_pair(
        g1, g2, zero, zero, occupancy_1=_ones(), occupancy_2=_ones(), config=LossConfig(), spec=SPEC
    )
    assert res.terms["data"] < 0.5 * res0.terms["data"]


def _car_pair(offset_cols=3.0):
    g1, g2, f_fw, f_bw, R, t = _static_pair(yaw=2.0, tx=0.4, ty=0.2)
    fw = f_fw.clone()
    fw[:, 0, CAR[0], CAR[1]] += offset_cols  # the car moves 3 cells further along the columns
    occ = (torch.rand(1, 1, N, N, dtype=DT) < 0.2).to(DT)  # sparse static world ...
    occ[..., CAR[0], CAR[1]] = 1.0  # ... and a fully observed car: ~15 % of the fit's weight
    return g1, g2, fw, f_bw, occ, R, t


def test_car_gets_a_low_motion_mask_and_a_low_spatial_mask_on_its_border():
    g1, g2, fw, bw, occ, R, t = _car_pair()
    cfg = LossConfig(fit_weights="occupancy")
    res = analyse_pair(g1, g2, fw, bw, occupancy_1=occ, occupancy_2=_ones(), config=cfg, spec=SPEC)
    # the reweighted fit ignores the car
    torch.testing.assert_close(res.R_fw, R, rtol=0, atol=1e-7)  # the car keeps a weight ~3e-8
    torch.testing.assert_close(res.t_fw, t, rtol=0, atol=1e-7)
    m = res.masks["motion_fw"][0, 0]
    assert m[CAR].max() < 0.5
    static = torch.ones(N, N, dtype=torch.bool)
    static[20:40, 12:32] = False
    assert m[static].min() > 0.99
    s = res.masks["spatial_fw"][0, 0]
    assert s[26:34, 15:17].max() < 0.2 and s[26:34, 27:29].max() < 0.2  # left and right edges
    assert s[23:25, 18:26].max() < 0.2 and s[35:37, 18:26].max() < 0.2  # top and bottom edges
    assert s[static].min() > 0.99 and s[28:32, 20:24].min() > 0.99  # away from edges


def test_without_reweighting_the_car_biases_the_fit():
    g1, g2, fw, bw, occ, R, t = _car_pair()
    plain = LossConfig(fit_weights="occupancy", fit_reweight_iters=0, use_occlusion=True)
    res = analyse_pair(
        g1, g2, fw, bw, occupancy_1=occ, occupancy_2=_ones(), config=plain, spec=SPEC
    )
    assert (res.t_fw - t).abs().max() > 0.03  # metres: the reason for the reweighting
    # the default (occupancy x m_data) excludes the car through the occlusion check alone
    res_d = analyse_pair(
        g1,
        g2,
        fw,
        bw,
        occupancy_1=occ,
        occupancy_2=_ones(),
        config=replace(plain, fit_weights="occupancy_x_mdata"),
        spec=SPEC,
    )
    assert res_d.masks["occlusion_fw"][0, 0][CAR].max() == 0
    torch.testing.assert_close(res_d.t_fw, t, rtol=0, atol=1e-8)


def _pyramid(levels=(64, 32, 16, 8), scale=0.5):
    fw = [(scale * torch.randn(1, 2, s, s, dtype=DT)).requires_grad_() for s in levels]
    bw = [(scale * torch.randn(1, 2, s, s, dtype=DT)).requires_grad_() for s in levels]
    return fw, bw


TERM_KEYS = {
    *(f"{k}{s}" for k in ("data", "motion", "spatial") for s in ("", "_fw", "_bw", "_weighted")),
    "mask_reg_data",
    "mask_reg_motion",
    "mask_reg_spatial",
    "mask_reg",
    "mask_reg_weighted",
}


def test_multiscale_total_finite_every_term_present_and_gradients_reach_every_level():
    g1, g2, *_ = _static_pair()
    occ = (torch.rand(1, 1, N, N, dtype=DT) < 0.3).to(DT)
    fw, bw = _pyramid((64, 32, 16, 8, 4, 2))  # six levels: the sixth has no weight
    res = compute_losses(
        g1, g2, fw, bw, occupancy_1=occ, occupancy_2=occ, config=LossConfig(), spec=SPEC
    )
    assert set(res.terms) == TERM_KEYS
    assert torch.isfinite(res.total) and all(torch.isfinite(v) for v in res.terms.values())
    parts = sum(
        res.terms[k]
        for k in ("data_weighted", "motion_weighted", "spatial_weighted", "mask_reg_weighted")
    )
    torch.testing.assert_close(res.total.detach(), parts)
    torch.testing.assert_close(res.terms["data"], res.terms["data_fw"] + res.terms["data_bw"])
    for name in ("occlusion", "motion", "spatial", "border"):
        for d in ("fw", "bw"):
            assert res.masks[f"{name}_{d}"].shape == (1, 1, N, N)
    assert (
        res.motion_flow_fw.shape == (1, 2, N, N)
        and res.R_bw.shape == (1, 2, 2)
        and res.t_fw.shape == (1, 2)
    )
    res.total.backward()
    for f in fw[:5] + bw[:5]:
        assert f.grad is not None and torch.isfinite(f.grad).all() and f.grad.abs().sum() > 0
    assert fw[5].grad is None and bw[5].grad is None


def test_pyramid_weights_scale_the_levels():
    g1, g2, *_ = _static_pair()
    fw, bw = _pyramid((64, 32))
    kw = dict(occupancy_1=_ones(), occupancy_2=_ones(), spec=SPEC)
    both = compute_losses(g1, g2, fw, bw, config=LossConfig(pyramid_weights=(1.0, 1.0)), **kw)
    first = compute_losses(g1, g2, fw[:1], bw[:1], config=LossConfig(pyramid_weights=(1.0,)), **kw)
    second = compute_losses(g1, g2, fw, bw, config=LossConfig(pyramid_weights=(0.0, 2.0)), **kw)
    torch.testing.assert_close(both.total, first.total + 0.5 * second.total)


def test_zero_weights_remove_terms():
    g1, g2, *_ = _static_pair()
    fw, bw = _pyramid((64, 32))
    kw = dict(occupancy_1=_ones(), occupancy_2=_ones(), spec=SPEC)
    unit = LossConfig(w_motion=1.0, w_spatial=1.0)  # each term's regulariser enters unscaled
    base = compute_losses(g1, g2, fw, bw, config=unit, **kw)
    no_motion = compute_losses(g1, g2, fw, bw, config=replace(unit, w_motion=0.0), **kw)
    assert no_motion.terms["motion_weighted"] == 0
    expected = base.total - base.terms["motion_weighted"] - base.terms["mask_reg_motion"]
    torch.testing.assert_close(no_motion.total, expected)
    no_reg = compute_losses(g1, g2, fw, bw, config=replace(unit, w_mask_reg=0.0), **kw)
    torch.testing.assert_close(no_reg.total, base.total - base.terms["mask_reg"])
    nothing = compute_losses(
        g1, g2, fw, bw, config=LossConfig(w_data=0.0, w_motion=0.0, w_spatial=0.0), **kw
    )
    assert nothing.total == 0
    nothing.total.backward()  # still connected to the flows, with zero gradient
    assert all(f.grad is None or torch.all(f.grad == 0) for f in fw + bw)


def test_without_motion_the_spatial_term_is_plain_second_order_smoothness():
    g1, g2, *_ = _static_pair()
    fw, bw = _pyramid((64,))
    cfg = LossConfig(use_motion=False, pyramid_weights=(1.0,))
    res = compute_losses(
        g1, g2, fw, bw, occupancy_1=_ones(), occupancy_2=_ones(), config=cfg, spec=SPEC
    )
    assert res.terms["motion_weighted"] == 0 and res.terms["mask_reg_spatial"] == 0
    assert res.terms["motion"] > 0  # still reported as a diagnostic
    valid = res.masks["border_fw"].clone()
    valid[..., [0, -1], :] = 0
    valid[..., :, [0, -1]] = 0
    per_cell = rho(second_order_residual(fw[0]).square().sum(1, keepdim=True))
    torch.testing.assert_close(res.terms["spatial_fw"], (per_cell * valid).sum() / valid.sum())
    assert res.masks["spatial_fw"].shape == (1, 1, N, N)  # the display map is still there


def test_empty_grids_and_zero_weights_stay_finite():
    g1, g2, *_ = _static_pair()
    fw, bw = _pyramid((64, 32))
    zero = torch.zeros(1, 1, N, N, dtype=DT)
    for cfg in (
        LossConfig(),
        LossConfig(stop_gradient_through_fit=False, grad_through_motion_mask=False),
    ):
        for f in fw + bw:
            f.grad = None
        res = compute_losses(
            g1 * 0, g2 * 0, fw, bw, occupancy_1=zero, occupancy_2=zero, config=cfg, spec=SPEC
        )
        assert torch.isfinite(res.total)
        torch.testing.assert_close(res.R_fw, torch.eye(2, dtype=DT)[None])
        torch.testing.assert_close(res.t_bw, torch.zeros(1, 2, dtype=DT))
        res.total.backward()
        assert all(torch.isfinite(f.grad).all() for f in fw + bw)


def test_gradient_through_the_fit_is_optional():
    g1, g2, f_fw, f_bw, *_ = _static_pair()
    occ = (torch.rand(1, 1, N, N, dtype=DT) < 0.5).to(DT)
    fw = [(f_fw + 0.3 * torch.randn_like(f_fw)).requires_grad_()]
    bw = [f_bw.clone().requires_grad_()]
    grads = {}
    for stop in (True, False):
        fw[0].grad = None
        cfg = LossConfig(w_data=0.0, w_spatial=0.0, stop_gradient_through_fit=stop)
        compute_losses(
            g1, g2, fw, bw, occupancy_1=occ, occupancy_2=occ, config=cfg, spec=SPEC
        ).total.backward()
        grads[stop] = fw[0].grad.clone()
        assert torch.isfinite(grads[stop]).all()
    assert not torch.allclose(grads[True], grads[False])


def test_input_shapes_are_checked():
    g1, g2, *_ = _static_pair()
    fw, bw = _pyramid((64,))
    with pytest.raises(ValueError, match="spec"):
        compute_losses(
            g1[..., :32, :32],
            g2[..., :32, :32],
            fw,
            bw,
            occupancy_1=_ones(),
            occupancy_2=_ones(),
            config=LossConfig(),
            spec=SPEC,
        )
    with pytest.raises(ValueError, match="occupancy_1"):
        compute_losses(
            g1,
            g2,
            fw,
            bw,
            occupancy_1=_ones()[0],
            occupancy_2=_ones(),
            config=LossConfig(),
            spec=SPEC,
        )
    with pytest.raises(ValueError, match="levels"):
        compute_losses(
            g1, g2, fw, [], occupancy_1=_ones(), occupancy_2=_ones(), config=LossConfig(), spec=SPEC
        )
    with pytest.raises(ValueError, match="full resolution"):
        analyse_pair(
            g1,
            g2,
            fw[0][..., :32, :32],
            bw[0][..., :32, :32],
            occupancy_1=_ones(),
            occupancy_2=_ones(),
            config=LossConfig(),
            spec=SPEC,
        )


def test_inference_mode_first_then_training_works():
    # the app analyses pairs under inference_mode, then a finetune job trains in-process
    spec = GridSpec(extent_m=4.8, cell_m=0.15)  # a size no other test caches
    g = torch.rand(1, 5, 32, 32)
    occ = torch.ones(1, 1, 32, 32)
    with torch.inference_mode():
        analyse_pair(
            g,
            g,
            torch.zeros(1, 2, 32, 32),
            torch.zeros(1, 2, 32, 32),
            occupancy_1=occ,
            occupancy_2=occ,
            config=LossConfig(),
            spec=spec,
        )
    fw = [torch.zeros(1, 2, 32, 32, requires_grad=True)]
    bw = [torch.zeros(1, 2, 32, 32, requires_grad=True)]
    cfg = LossConfig(stop_gradient_through_fit=False)
    compute_losses(
        g, g, fw, bw, occupancy_1=occ, occupancy_2=occ, config=cfg, spec=spec
    ).total.backward()
    assert torch.isfinite(fw[0].grad).all()


@pytest.mark.parametrize(
    "weights",
    [
        {"w_data": 2.0, "w_motion": 0.1, "w_spatial": 0.0, "w_mask_reg": 0.5},
        {"w_data": 0.0, "w_motion": 0.0, "w_spatial": 0.0},
        {"w_motion": 1.0, "use_spatial": False},
    ],
)
def test_reweight_losses_equals_recomputing_with_the_new_weights(weights):
    """The app's sliders: the losses of one pair under other weights, from the numbers
    already computed, are the ones a fresh analysis gives."""
    from flowcore.losses import reweight_losses

    g1, g2, f_fw, f_bw, _, _ = _static_pair()
    f_fw = f_fw + 0.3 * torch.rand_like(f_fw)  # not the exact flow: every term non-zero

    def losses(cfg):
        res = analyse_pair(
            g1, g2, f_fw, f_bw, occupancy_1=_ones(), occupancy_2=_ones(), config=cfg, spec=SPEC
        )
        return {k: float(v) for k, v in res.terms.items()} | {"total": float(res.total)}

    before = losses(LossConfig())
    cfg = replace(LossConfig(), **weights)
    got, want = reweight_losses(before, cfg), losses(cfg)
    assert got.keys() == want.keys()
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-9, abs=1e-12), k
