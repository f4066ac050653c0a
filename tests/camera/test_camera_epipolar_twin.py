"""Epipolar errors, the 8-point fit and the reference mask on twin 09's camera truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.camera.fundamental import (
    REFERENCE_SCALE_PX,
    dense_epipolar_error,
    fit_fundamental,
    reference_mask,
)
from flowcore.camera.odometry import fundamental_np
from flowcore.errors import DegenerateInputError

CROSSING, STRAIGHT = 645, 167  # conftest.py
MOVERS = (57, 1)  # the two cars crossing the view at frame 645


def _errors(p):
    F = fundamental_np(p.K, p.T_cam[:3, :3], p.T_cam[:3, 3])
    return dense_epipolar_error(p.gt.flow, F)


def test_ground_truth_flow_is_on_the_true_epipolar_lines_where_static(twin_pair):
    for i in (CROSSING, STRAIGHT):
        p = twin_pair(i)
        e = _errors(p)
        static = np.isfinite(e) & (p.gt.moving_mask == 1)
        print(
            f"frame {i}: static median {np.median(e[static]):.2e} px, p99 {np.percentile(e[static], 99):.2e}"
        )
        assert np.median(e[static]) < 1e-3 and np.percentile(e[static], 99) < 1e-2


def test_crossing_movers_are_far_from_the_true_epipolar_lines(twin_pair):
    p = twin_pair(CROSSING)
    e = _errors(p)
    for k in MOVERS:
        sel = (p.gt.instance_id == k) & (p.gt.moving_mask == 0) & np.isfinite(e)
        assert sel.sum() > 1000
        print(f"agent {k}: {sel.sum()} px, median epipolar error {np.median(e[sel]):.2f} px")
        assert np.median(e[sel]) > 1.0


def test_eight_point_reference_mask_separates_the_moving_pixels(twin_pair):
    for i, min_iou in ((CROSSING, 0.9), (STRAIGHT, 0.1)):
        p = twin_pair(i)
        fit = fit_fundamental(p.gt.flow)
        m_ref = reference_mask(fit.error_px)
        valid = np.isfinite(fit.error_px)
        out = valid & (m_ref < 0.5)  # m_ref = 0.5 at 0.74 tau
        moving = valid & (p.gt.moving_mask == 0)
        iou = (out & moving).sum() / (out | moving).sum()
        static_kept = (m_ref[valid & ~moving] > 0.9).mean()
        print(
            f"frame {i}: reference-mask IoU with the moving mask {iou:.3f}, static kept {static_kept:.4f}"
        )
        assert iou > min_iou and static_kept > 0.999
        # the 8-point F puts the static pixels on their lines as the true F does
        assert np.median(fit.error_px[valid & ~moving]) < 0.05


def test_reference_mask_soft_threshold_values():
    e = np.array([0.0, 0.74 * REFERENCE_SCALE_PX, REFERENCE_SCALE_PX, 1.5, np.nan, np.inf])
    m = reference_mask(e)
    assert m[0] == 1.0 and abs(m[1] - 0.5) < 0.01 and abs(m[2] - 0.238) < 0.01
    assert m[3] < 0.05 and m[4] == 0.0 and m[5] == 0.0
    assert torch.allclose(reference_mask(torch.from_numpy(e)), torch.from_numpy(m))


def test_eight_point_methods_and_degenerate_input(twin_pair):
    p = twin_pair(CROSSING)
    static = p.gt.moving_mask == 1
    for method in ("8point", "ransac"):
        fit = fit_fundamental(p.gt.flow, static, method=method)
        e = fit.error_px[static & np.isfinite(fit.error_px)]
        assert np.median(e) < 0.05, method
    with pytest.raises(DegenerateInputError):
        fit_fundamental(p.gt.flow, np.zeros_like(static))


def test_box_motions_reproduce_the_agents_ground_truth_flow(twin_pair):
    """The scorer's true agent motions (truth.agent_camera_motions) are what the twin's
    camera flow of each agent follows: depth back-projected, moved, projected."""
    p = twin_pair(CROSSING)
    h, w = p.gt.depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    for k in MOVERS:
        sel = (p.gt.instance_id == k) & np.isfinite(p.gt.flow).all(0)
        x1 = np.stack([u[sel], v[sel], np.ones(sel.sum())])
        pts = np.linalg.inv(p.K) @ x1 * p.gt.depth[sel]
        T = p.agents[k]
        x2 = p.K @ (T[:3, :3] @ pts + T[:3, 3:])
        err = np.linalg.norm(x2[:2] / x2[2] - x1[:2] - p.gt.flow[:, sel], axis=0)
        assert np.median(err) < 1e-3, k
