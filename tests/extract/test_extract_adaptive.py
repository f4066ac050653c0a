"""The adaptive extraction (issue 20): thresholds from the flow's own residual spread,
confidence weights, spatial coherence, the multi-model scheme, on synthetic flows with
known movers and noise where the fixed ground-truth threshold fails."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.extract import ExtractConfig, extract_motions
from flowcore.extract.adaptive import (
    adaptive_threshold,
    coherent_mask,
    consistency_weights,
    robust_sigma,
)
from flowcore.extract.config import ADAPTIVE
from flowcore.grid.gt import rigid_flow_cells
from flowcore.grid.spec import GridSpec

SPEC = GridSpec(extent_m=19.2, cell_m=0.15)  # 128 x 128
N = SPEC.size


def _rot(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


EGO = (_rot(1.0), np.array([-1.0, 0.05]))
CAR = (_rot(-2.0), np.array([-3.5, 0.3]))  # oncoming: ~17 cells off the ego flow


def _box(r0, r1, c0, c1) -> np.ndarray:
    m = np.zeros((N, N), bool)
    m[r0:r1, c0:c1] = True
    return m


def _noisy_scene(sigma_cells: float, *, seed: int = 0, outliers: float = 0.0):
    """Ego flow everywhere, CAR on a box, Gaussian noise of ``sigma_cells`` per component
    on every cell, a fraction ``outliers`` of the static cells with gross errors."""
    rng = np.random.default_rng(seed)
    car = _box(30, 50, 40, 60)
    flow = rigid_flow_cells(*EGO, SPEC)
    flow[:, car] = rigid_flow_cells(*CAR, SPEC)[:, car]
    flow = flow + rng.normal(0.0, sigma_cells, flow.shape)
    if outliers:
        bad = (rng.random((N, N)) < outliers) & ~car
        flow[:, bad] += rng.uniform(-6, 6, (2, int(bad.sum())))
    w = (rng.random((N, N)) < 0.6).astype(np.float64)
    return flow, w, car


def _iou(a, b) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_robust_sigma_recovers_the_noise_scale_despite_outliers():
    rng = np.random.default_rng(1)
    e = rng.normal(0.0, 0.7, (20000, 2))
    e[:3000] = rng.uniform(-20, 20, (3000, 2))  # 15 % gross outliers
    assert robust_sigma(e) == pytest.approx(0.7, rel=0.2)
    # the plain standard deviation is ruined by them
    assert e.std() > 3.0
    assert robust_sigma(np.zeros((0, 2))) == 0.0


def test_adaptive_threshold_is_k_sigma_clipped():
    assert adaptive_threshold(0.4, k=3, floor=0.5, ceil=3.0) == pytest.approx(1.2)
    assert adaptive_threshold(1e-6, k=3, floor=0.5, ceil=3.0) == 0.5
    assert adaptive_threshold(5.0, k=3, floor=0.5, ceil=3.0) == 3.0
    with pytest.raises(ValueError):
        adaptive_threshold(1.0, k=3, floor=2.0, ceil=1.0)


@pytest.mark.parametrize("sigma", [0.4, 0.7])
def test_fixed_threshold_fails_on_noisy_flow_where_mad_succeeds(sigma):
    flow, w, car = _noisy_scene(sigma, outliers=0.05)
    occ = w > 0
    static = occ & ~car
    fixed = extract_motions(flow, w, SPEC, depth=2, config=ExtractConfig())
    adaptive = extract_motions(flow, w, SPEC, depth=2, config=ADAPTIVE)
    # the fixed 0.5-cell threshold keeps only the part of the static world whose noise
    # happens to be small, and breaks the car into noise
    assert _iou(fixed[0].mask, static) < 0.75
    fixed_car = max((_iou(lv.mask, occ & car) for lv in fixed[1:]), default=0.0)
    assert fixed_car < 0.5
    # the MAD threshold follows the noise: ~3 sigma
    assert adaptive.sigma_cells == pytest.approx(sigma, rel=0.3)
    assert adaptive.threshold_cells == pytest.approx(3 * adaptive.sigma_cells, rel=1e-6)
    assert _iou(adaptive[0].mask, static) > 0.85
    assert len(adaptive) == 2
    assert _iou(adaptive[1].mask, occ & car) > 0.8


def test_mad_threshold_keeps_the_ground_truth_floor_on_exact_flow():
    flow, w, car = _noisy_scene(0.0)
    ex = extract_motions(flow, w, SPEC, depth=2, config=ADAPTIVE)
    assert ex.sigma_cells < 1e-6
    assert ex.threshold_cells == pytest.approx(ADAPTIVE.inlier_threshold)
    assert _iou(ex[1].mask, (w > 0) & car) > 0.99


def test_static_fragment_with_bad_flow_is_no_mover():
    """A static patch whose flow is off by ~1.5 thresholds (a badly estimated static
    structure) is an ego outlier but no level with the mover margin; a real mover is."""
    flow, w, car = _noisy_scene(0.3, seed=3)
    patch = _box(90, 110, 80, 100)
    flow[:, patch] += 1.5 * 3 * 0.3 / np.sqrt(2)  # ~1.5 thresholds along the diagonal
    ex = extract_motions(flow, w, SPEC, depth=4, config=ADAPTIVE)
    occ = w > 0
    assert any(_iou(lv.mask, occ & car) > 0.8 for lv in ex[1:])
    assert all(_iou(lv.mask, occ & patch) < 0.5 for lv in ex[1:])
    no_margin = extract_motions(
        flow,
        w,
        SPEC,
        depth=4,
        config=ExtractConfig(threshold_mode="mad", coherence=True, mover_margin=0.5),
    )
    assert any(_iou(lv.mask, occ & patch) > 0.5 for lv in no_margin[1:])


def test_multi_model_scheme_recovers_two_adjacent_movers():
    """Two cars side by side form one connected outlier component: the multi-model fit
    separates them by motion."""
    flow, w, _ = _noisy_scene(0.0)
    a, b = _box(60, 80, 20, 40), _box(60, 80, 40, 60)
    other = (_rot(3.0), np.array([0.5, 1.5]))
    flow = rigid_flow_cells(*EGO, SPEC)
    flow[:, a] = rigid_flow_cells(*CAR, SPEC)[:, a]
    flow[:, b] = rigid_flow_cells(*other, SPEC)[:, b]
    occ = w > 0
    cfg = ExtractConfig(scheme="multi", threshold_mode="mad", coherence=True)
    ex = extract_motions(flow, w, SPEC, depth=3, config=cfg)
    assert len(ex) == 3
    best = {name: max(_iou(lv.mask, occ & m) for lv in ex[1:]) for name, m in (("a", a), ("b", b))}
    assert best["a"] > 0.9 and best["b"] > 0.9, best


def test_coherent_mask_drops_fragments_and_fills_holes():
    mask = _box(10, 30, 10, 30)
    mask[18:21, 18:21] = False  # a hole
    mask[100, 100] = mask[101, 101] = True  # a two-cell fragment
    cand = np.ones((N, N), bool)
    out = coherent_mask(mask, cand, min_cells=8, merge_gap=2)
    assert out[19, 19] and not out[100, 100]
    assert out.sum() == 400
    # holes are filled only with candidate cells
    out2 = coherent_mask(mask, cand & ~_box(18, 21, 18, 21), min_cells=8, merge_gap=2)
    assert not out2[19, 19]


def test_consistency_weights_down_weight_inconsistent_cells():
    fw = np.zeros((2, 32, 32), np.float32)
    fw[0] = 2.0
    bw = -fw.copy()
    bw[:, :, 16:] = 3.0  # the right half disagrees
    wgt = consistency_weights(fw, bw, floor=0.1)
    assert wgt[:, 2:12].min() == pytest.approx(1.0)
    assert wgt[:, 20:].max() == pytest.approx(0.1)
