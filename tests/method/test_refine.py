"""Object refinement of the network's flow (flowcore/refine.py): on a drawn street the
static cells snap to the ego flow, a car the network saw only blurred gets its true shift,
and the pipeline refines its own flow, never a baseline's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.pipeline import FlowPipeline
from flowcore.refine import DEFAULT_REFINE, REFINE_MODES, check_refine_mode, refine_objects


def _car() -> np.ndarray:
    car = np.full((6, 12), 90, np.uint8)
    car[:, 3:9] = 140
    car[:, :2] = 60
    car[0], car[-1] = 70, 70
    return car


def _street(ego_cols: int, car_cols: int):
    """Walls with pillars moved ``ego_cols`` by the ego motion and a car moved ``car_cols``
    more on the grid. Returns (a, b, ego flow (2, H, W), car mask in a)."""
    a, b = np.zeros((96, 96), np.uint8), np.zeros((96, 96), np.uint8)
    for img, off in ((a, 0), (b, ego_cols)):
        img[8:10, 4 + off : 90 + off] = 180
        for c in range(6, 88, 9):
            img[10:13, c + off : c + off + 2] = 220
    a[50:56, 30:42] = _car()
    c = 30 + ego_cols + car_cols
    b[50:56, c : c + 12] = _car()
    ego = np.zeros((2, 96, 96), np.float32)
    ego[0] = ego_cols
    car = np.zeros((96, 96), bool)
    car[50:56, 30:42] = True
    return a, b, ego, car


def test_a_blurred_mover_gets_its_true_shift_and_the_walls_the_ego_flow():
    a, b, ego, car = _street(4, 9)
    rng = np.random.default_rng(0)
    net = ego + rng.normal(0.0, 0.25, ego.shape).astype(np.float32)  # a network's noise
    net[0, car] += 4.0  # it sees the car move, but less than half of its 9 cells
    out = refine_objects(a, b, net, -net, ego)
    assert out.n_objects == 1 and out.moving[car].all()
    np.testing.assert_allclose(out.flow[0, car], 4 + 9, atol=0.2)
    np.testing.assert_allclose(out.flow[1, car], 0.0, atol=0.2)
    walls = a > 150
    assert not out.moving[walls].any()
    np.testing.assert_array_equal(out.flow[:, walls], ego[:, walls])  # exactly the ego flow
    empty = (a == 0) & ~out.moving
    empty &= ~np.isin(np.arange(96), range(24, 60))[:, None]  # away from the grown car
    np.testing.assert_array_equal(out.flow[:, empty], net[:, empty])  # no evidence: kept


def test_a_still_street_is_left_on_the_ego_flow():
    a, b, ego, car = _street(5, 0)
    out = refine_objects(a, b, ego.copy(), -ego, ego)
    assert out.n_objects == 0 and not out.moving.any()
    np.testing.assert_array_equal(out.flow, ego)


def test_refine_modes_are_checked():
    assert DEFAULT_REFINE in REFINE_MODES and check_refine_mode("none") == "none"
    with pytest.raises(ValueError, match="objects"):
        check_refine_mode("icp")


def test_the_pipeline_refines_its_network_flow_and_not_a_baseline():
    from flowcore.sources import open_sequence

    seq = open_sequence("09")
    f1, f2 = seq.frame(0), seq.frame(1)
    pipe = FlowPipeline.untrained(refine="objects")
    r = pipe.run(f1, f2)
    assert r.refined_flow is not None and r.refined_moving_mask is not None
    assert r.output_flow is r.refined_flow and "refine" in r.timings_ms
    np.testing.assert_array_equal(r.views()["refined_flow"], r.refined_flow)
    plain = FlowPipeline.untrained(refine="none").run(f1, f2, grid_1=r.grid_1, grid_2=r.grid_2)
    assert plain.refined_flow is None and plain.output_flow is plain.flow_fw
    np.testing.assert_array_equal(plain.flow_fw, r.flow_fw)  # the network's flow is the same

    def zero(inputs):
        z = torch.zeros((1, 2, *inputs.spec.shape))
        return z, z

    base = pipe.run(f1, f2, grid_1=r.grid_1, grid_2=r.grid_2, flow_fn=zero)
    assert base.refined_flow is None  # a baseline's flow is scored as it is
    zero.network_flow = True  # a FlowFn that runs the network is refined like the model
    assert pipe.run(f1, f2, grid_1=r.grid_1, grid_2=r.grid_2, flow_fn=zero).refined_flow is not None
