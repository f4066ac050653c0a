"""The frontend's UnFlow losses: census, smoothness, occlusion, over a FlowNetC pyramid."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.camera.census import census_distance, census_transform, soft_hamming
from flowcore.camera.frontend import (
    CameraLossConfig,
    CameraMotionInputs,
    analyse_camera_pair,
    build_camera_frontend,
    camera_frontend_loss,
    image_to_tensor,
)
from flowcore.camera.geometry import fundamental_from_motion, motion_from_params
from flowcore.camera.motion import backward_fundamental
from flowcore.model import ModelConfig

CROSSING = 645  # the pair 645 -> 646 (conftest.py)


def _textured(h=64, w=96, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    base = torch.rand(1, 3, h // 4, w // 4, generator=g)
    return torch.nn.functional.interpolate(base, size=(h, w), mode="bilinear", align_corners=False)


def test_census_of_identical_images_is_zero_and_of_a_shifted_image_is_not():
    img = _textured()
    zero = torch.zeros(1, 2, *img.shape[-2:])
    d_same = census_distance(img, img, zero)
    assert float(d_same[..., 3:-3, 3:-3].max()) < 1e-2  # the warp reproduces the image
    shifted = torch.roll(img, shifts=3, dims=-1)  # image 2 = image 1 moved 3 px right
    d_shift = census_distance(img, shifted, zero)[..., 3:-3, 6:-6]
    assert float(d_shift.mean()) > 5.0
    # the flow that undoes the shift brings it back to ~0
    f = torch.zeros_like(zero)
    f[:, 0] = 3.0
    assert float(census_distance(img, shifted, f)[..., 3:-3, 6:-9].max()) < 1e-2
    # the transform is invariant to a brightness offset
    t1, t2 = census_transform(img), census_transform((img + 0.1).clamp(0, 1.5))
    assert float(soft_hamming(t1, t2)[..., 3:-3, 3:-3].max()) < 1e-6


def test_ground_truth_flow_lowers_the_census_loss_on_the_twin(twin_pair):
    p = twin_pair(CROSSING)
    im1, im2 = image_to_tensor(p.image_1), image_to_tensor(p.image_2)
    flow = torch.from_numpy(np.nan_to_num(p.gt.flow))[None]
    vis = torch.from_numpy((p.gt.visible_next > 0).astype(np.float32))[None, None]
    mean = lambda d: float((d * vis).sum() / vis.sum())  # noqa: E731
    d_zero = mean(census_distance(im1, im2, torch.zeros_like(flow)))
    d_gt = mean(census_distance(im1, im2, flow))
    print(f"census on visible pixels: zero flow {d_zero:.2f}, ground truth {d_gt:.2f}")
    assert d_gt < 0.6 * d_zero


def test_frontend_pyramid_loss_has_every_term_and_gradients():
    torch.manual_seed(0)
    net = build_camera_frontend(ModelConfig(in_channels=3, width_mult=0.125))
    im1 = _textured(64, 128, 1)
    im2 = torch.roll(im1, shifts=2, dims=-1)
    fw, bw = net(im1, im2), net(im2, im1)
    assert len(fw) == 5 and fw[0].shape == (1, 2, 16, 32)
    res = camera_frontend_loss(im1, im2, fw, bw, CameraLossConfig())
    res.total.backward()
    for k in ("census", "fb", "smooth", "motion", "mask_reg_data", "census_weighted"):
        assert torch.isfinite(res.terms[k]), k
    weighted = sum(res.terms[f"{k}_weighted"] for k in ("census", "fb", "smooth", "motion"))
    assert torch.isclose(weighted + res.terms["mask_reg_weighted"], res.total.detach())
    grads = [p.grad for p in net.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert res.masks["occlusion_fw"].shape == (1, 1, 64, 128)


def test_smoothness_and_occlusion_on_hand_built_flows():
    im1 = _textured(48, 64, 2)
    im2 = torch.roll(im1, shifts=2, dims=-1)
    const = torch.zeros(1, 2, 48, 64)
    const[:, 0] = 2.0
    # constant flow and its exact inverse: smooth (rho(0) only) and nothing occluded
    res = analyse_camera_pair(im1, im2, const, -const)
    assert torch.isclose(res.terms["smooth_fw"], torch.tensor(1e-3**0.45), rtol=1e-4)
    occ = res.masks["occlusion_fw"][..., :, :-3]  # the last columns leave the image
    assert float(occ.min()) == 1.0
    rough = const.clone()
    rough[:, :, ::2] += 3.0
    assert (
        analyse_camera_pair(im1, im2, rough, -const).terms["smooth_fw"]
        > 10 * res.terms["smooth_fw"]
    )
    # a backward flow that does not return flags pixels occluded
    assert float(analyse_camera_pair(im1, im2, const, const).masks["occlusion_fw"].mean()) < 0.1


def test_motion_term_enters_the_total_with_its_reference_regulariser():
    im1 = _textured(48, 64, 3)
    im2 = torch.roll(im1, shifts=1, dims=-1)
    K = torch.tensor([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]])
    R, t = motion_from_params(torch.tensor([[0.0, 0.0, 0.0, 0.0, 1.5]]))  # sideways
    F = fundamental_from_motion(K, R, t)
    flow = torch.zeros(1, 2, 48, 64, requires_grad=True)
    m = torch.full((1, 1, 48, 64), 0.9)
    ref = torch.ones(1, 1, 48, 64)
    mi = CameraMotionInputs(F, backward_fundamental(F), m, m, ref, ref)
    cfg = CameraLossConfig(w_motion=1.0, pyramid_weights=(1.0,))
    res = camera_frontend_loss(im1, im2, [flow], [torch.zeros_like(flow)], cfg, motion=mi)
    assert res.terms["motion"] > 0 and res.terms["mask_reg_motion"] > 0
    res.total.backward()
    assert flow.grad is not None and float(flow.grad.abs().sum()) > 0


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="in_channels must be 3"):
        build_camera_frontend(ModelConfig(in_channels=5))
    with pytest.raises(ValueError, match="images"):
        camera_frontend_loss(torch.zeros(1, 3, 8, 8), torch.zeros(1, 3, 8, 9), [], [])
