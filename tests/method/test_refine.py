"""Object refinement of the network's flow (flowcore/refine.py): on a drawn street the
static cells snap to the ego flow, a car the network saw only blurred gets its true shift,
and the pipeline refines its own flow, never a baseline's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.pipeline import FlowPipeline
from flowcore.refine import (
    DEFAULT_REFINE,
    REFINE_MODES,
    check_refine_mode,
    refine_mover_shifts,
    refine_objects,
    refine_small_objects,
    refine_walkers,
)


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


def test_a_cyclist_moves_and_a_post_stays_whatever_the_network_says():
    # a cyclist of 8 cells rides 3 rows (0.45 m) beyond the ego motion of 3 columns; a post
    # of 4 cells stands still; a walker of 4 cells steps 1 row, below the 2-cell threshold.
    # The network's flow on all three is noise of a cell or two.
    a, b = np.zeros((64, 64), np.uint8), np.zeros((64, 64), np.uint8)
    rider = np.array([[120, 150], [170, 160], [140, 110], [90, 130]], np.uint8)
    a[20:24, 20:22], b[23:27, 23:25] = rider, rider
    post = np.array([[200, 90], [90, 200]], np.uint8)
    a[40:42, 40:42], b[40:42, 43:45] = post, post
    walker = np.array([[100, 180], [180, 100]], np.uint8)
    a[40:42, 10:12], b[41:43, 13:15] = walker, walker
    ego = np.zeros((2, 64, 64), np.float32)
    ego[0] = 3.0
    rng = np.random.default_rng(1)
    net = ego + rng.normal(0.0, 1.2, ego.shape).astype(np.float32)
    out = refine_small_objects(a, b, net.copy(), np.zeros((64, 64), bool), ego, net)
    assert out.n_objects == 1
    r = np.zeros((64, 64), bool)
    r[20:24, 20:22] = True
    assert out.moving[r].all() and out.moving.sum() == r.sum()
    np.testing.assert_allclose(out.flow[0, r], 3.0, atol=0.2)
    np.testing.assert_allclose(out.flow[1, r], 3.0, atol=0.2)
    for still in (np.s_[40:42, 40:42], np.s_[40:42, 10:12]):  # both take the ego flow
        np.testing.assert_array_equal(out.flow[(slice(None), *still)], ego[(slice(None), *still)])
    empty = a == 0
    np.testing.assert_array_equal(out.flow[:, empty], net[:, empty])  # no object: kept
    # a cell of the cyclist already held by a mover leaves the whole cyclist alone
    held = np.zeros((64, 64), bool)
    held[20, 20] = True
    kept = refine_small_objects(a, b, net.copy(), held, ego, net)
    np.testing.assert_array_equal(kept.flow[:, r], net[:, r])


def test_a_movers_shift_is_refined_below_the_cell():
    # a smooth roof (heights up to 2.4 m) moves 2.4 columns and -0.3 rows beyond the ego
    # motion of 1 column; the registration said 2 columns and 0 rows
    rows, cols = np.mgrid[0:64, 0:64].astype(np.float64)

    def roof(c0, r0):
        h = 2.4 * np.exp(-(((cols - c0) / 4.0) ** 2 + ((rows - r0) / 2.5) ** 2))
        return np.clip(h / 3.0 * 255.0, 0, 255).astype(np.uint8)

    a, b = roof(30.0, 30.0), roof(30.0 + 1.0 + 2.4, 30.0 - 0.3)
    ego = np.zeros((2, 64, 64), np.float32)
    ego[0] = 1.0
    moving = a > 0.3 / 3.0 * 255.0
    flow = ego.copy()
    flow[0, moving] += 2.0
    out = refine_mover_shifts(a, b, flow, moving, ego)
    np.testing.assert_allclose(out[0, moving] - 1.0, 2.4, atol=0.1)
    np.testing.assert_allclose(out[1, moving], -0.3, atol=0.1)
    np.testing.assert_array_equal(out[:, ~moving], flow[:, ~moving])  # only the mover
    # no mover: nothing changes
    np.testing.assert_array_equal(refine_mover_shifts(a, b, flow, np.zeros_like(moving), ego), flow)


def _blob(rows, cols, r0: float, c0: float, peak_m: float) -> np.ndarray:
    """(H, W) uint8 max-height image of a round object (1.5 cells wide) at (r0, c0)."""
    h = peak_m * np.exp(-(((rows - r0) / 1.5) ** 2 + ((cols - c0) / 1.5) ** 2))
    return np.clip(h / 3.0 * 255.0, 0, 255).astype(np.uint8)


def test_a_walker_is_found_over_three_scans_and_a_post_stays():
    # the ego moves 2 columns a frame; a walker steps 0.8 row a frame beyond it (below the
    # two-scan rule's 2 cells), a post stands still. Frame 0 is before frame 1, frame 2 after.
    rows, cols = np.mgrid[0:64, 0:64].astype(np.float64)
    walker = [_blob(rows, cols, 20.0 + 0.8 * (k - 1), 20.0 + 2.0 * k, 1.7) for k in range(3)]
    post = [_blob(rows, cols, 40.0, 40.0 + 2.0 * k, 1.2) for k in range(3)]
    i0, i1, i2 = (np.maximum(w, p) for w, p in zip(walker, post, strict=True))
    ego_fw, ego_bw = np.zeros((2, 64, 64), np.float32), np.zeros((2, 64, 64), np.float32)
    ego_fw[0], ego_bw[0] = 2.0, -2.0
    out = refine_walkers(i0, i1, i2, ego_fw.copy(), np.zeros((64, 64), bool), ego_fw, ego_bw)
    w1 = walker[1] > 0.3 / 3.0 * 255.0
    assert out.n_objects == 1 and out.moving[w1].all() and out.moving.sum() == w1.sum()
    np.testing.assert_allclose(out.flow[1, w1], 0.75, atol=0.01)  # the 0.25-cell search
    np.testing.assert_array_equal(out.flow[0, w1], 2.0)
    np.testing.assert_array_equal(out.flow[:, ~w1], ego_fw[:, ~w1])  # the post stays
    # a walker already held by a mover is left as it is
    kept = refine_walkers(i0, i1, i2, ego_fw.copy(), w1, ego_fw, ego_bw)
    assert kept.n_objects == 0
    np.testing.assert_array_equal(kept.flow, ego_fw)
    # a step that the scan before does not repeat (noise in one scan) is not a walker
    jitter = refine_walkers(i1, i1, i2, ego_fw.copy(), np.zeros((64, 64), bool), ego_fw, ego_bw)
    assert jitter.n_objects == 0


def test_the_pipeline_reads_the_scan_before_only_to_refine():
    from flowcore.sources import open_sequence

    seq = open_sequence("09")
    f0, f1, f2 = seq.frame(0), seq.frame(1), seq.frame(2)
    pipe = FlowPipeline.untrained(refine="ego_objects")
    asked = []

    def before():
        asked.append(1)
        return pipe.grids(f0)

    flow = pipe.run_flow(f1, f2, grid_0=before)
    assert not asked  # not before the analysis
    r = pipe.analyse(flow)
    assert asked == [1] and r.refined_flow is not None
    two = pipe.run(f1, f2, grid_1=r.grid_1, grid_2=r.grid_2)  # without it: two scans
    np.testing.assert_array_equal(two.flow_fw, r.flow_fw)
    # a baseline's flow is not refined, and the scan before is never made for it
    asked.clear()
    pipe.run(f1, f2, flow_fn=lambda i: (torch.zeros((1, 2, *i.spec.shape)),) * 2, grid_0=before)
    assert not asked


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


def _scene_points(rng: np.random.Generator) -> np.ndarray:
    """(N, 3) a static world in frame 1: flat ground, and boxes of many heights (poles,
    cars, walls) scattered over the 60 m grid, densely sampled."""
    ground = np.c_[rng.uniform(-30, 30, (60000, 2)), np.full(60000, -1.73)]
    parts = [ground]
    for _ in range(60):
        cx, cy = rng.uniform(-27, 27, 2)
        lx, ly = rng.uniform(0.3, 4.0, 2)
        top = rng.uniform(0.5, 2.5)
        n = 1500
        parts.append(
            np.c_[
                cx + rng.uniform(-lx / 2, lx / 2, n),
                cy + rng.uniform(-ly / 2, ly / 2, n),
                -1.73 + rng.uniform(0.0, top, n),
            ]
        )
    return np.concatenate(parts)


def _moved(points: np.ndarray, yaw_deg: float, t_xy: tuple[float, float]) -> np.ndarray:
    """The same world seen from frame 2: x_2 = R x_1 + t for T_2_from_1 (yaw, t)."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    out = points.copy()
    out[:, :2] = points[:, :2] @ np.array([[c, s], [-s, c]]) + np.asarray(t_xy)
    return out


def _se2(yaw_deg: float, t_xy) -> np.ndarray:
    from flowcore.eval.trajectory import se2_to_se3

    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    return se2_to_se3(np.array([[c, -s], [s, c]]), np.asarray(t_xy, np.float64))


def _grid_heights(points: np.ndarray):
    from flowcore.grid import compute_grid
    from flowcore.grid.spec import GridSpec

    spec = GridSpec()
    pts = np.c_[points, np.full(len(points), 0.5)].astype(np.float32)
    g = compute_grid(pts, spec)
    return g.layer("max_height"), g.layer("count") > 0, spec


def test_the_ego_registration_recovers_a_known_motion_from_a_perturbed_start():
    from flowcore.refine import EGO_MIN_HEIGHT_M, refine_ego

    rng = np.random.default_rng(3)
    world = _scene_points(rng)
    true_yaw, true_t = 0.8, (-1.05, 0.12)
    h1, occ1, spec = _grid_heights(world)
    h2, _, _ = _grid_heights(_moved(world, true_yaw, true_t))
    start = _se2(true_yaw + 0.3, (true_t[0] + 0.09, true_t[1] - 0.06))  # a network's error
    cells = occ1 & (h1 >= EGO_MIN_HEIGHT_M)
    T = refine_ego(h1, h2, cells, start, spec)
    yaw = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
    assert abs(yaw - true_yaw) < 0.05  # from 0.3 deg off
    assert np.linalg.norm(T[:2, 3] - true_t) < 0.03  # from 0.11 m off


def test_the_ego_registration_keeps_its_start_without_evidence():
    from flowcore.grid.spec import GridSpec
    from flowcore.refine import refine_ego

    spec = GridSpec()
    flat = np.zeros(spec.shape)
    start = _se2(0.5, (-1.0, 0.0))
    few = np.zeros(spec.shape, bool)
    few[10, 10:20] = True
    np.testing.assert_array_equal(refine_ego(flat, flat, few, start, spec), start)
    everywhere = np.ones(spec.shape, bool)  # flat images: no gradient, no better cost
    np.testing.assert_allclose(refine_ego(flat, flat, everywhere, start, spec), start)


def test_eval_refines_by_default_and_says_so_and_refine_none_turns_it_off():
    import contextlib
    import io
    import json

    from flowcore.cli import main

    def eval_json(*argv):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(["eval", "--seq", "09", "--frames", "0:3", "--json", *argv]) == 0
        return json.loads(out.getvalue())

    refined = eval_json()
    assert refined["refine"] == "ego_objects"
    rows = {r["method"]: r for r in refined["rows"]}
    assert list(rows) == ["model", "network"]
    plain = eval_json("--refine", "none")
    assert plain["refine"] == "none" and [r["method"] for r in plain["rows"]] == ["model"]
    # the unrefined row of the refined run is the plain run's model row
    for k in ("iou_pct", "epe_static", "epe_moving"):
        assert rows["network"][k] == pytest.approx(plain["rows"][0][k], rel=1e-6)
