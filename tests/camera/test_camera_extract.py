"""The camera's recursive extraction: a hand-built scene, and the CLI on twin 09."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowcore.camera.extract import CameraExtractConfig, extract_camera_motions
from flowcore.camera.odometry import direction_error_deg, rotation_error_deg
from flowcore.cli import main
from flowcore.conventions import se3_from_xyz_rpy
from flowcore.errors import DegenerateInputError
from flowcore.viz.png import decode_png

K = np.array([[120.0, 0.0, 80.0], [0.0, 120.0, 30.0], [0.0, 0.0, 1.0]])
H, W = 60, 160
FRAME = 646  # the pair (645, 646): cars 57 and 1 crossing, cyclist 155, car 56 (conftest)


def _flow(T, depth):
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    p2 = T[:3, :3] @ (rays * depth.ravel()) + T[:3, 3:]
    x2 = K @ p2
    return (x2[:2] / x2[2] - np.stack([u.ravel(), v.ravel()])).reshape(2, H, W)


def test_hand_built_scene_gives_ego_and_two_objects():
    rng = np.random.default_rng(0)
    depth = 8.0 + 30.0 * rng.random((H, W))
    ego = se3_from_xyz_rpy(0.02, 0.01, -1.0, 0.001, 0.004, -0.02)  # forward, turning
    car = se3_from_xyz_rpy(0.8, 0.0, -0.6, 0.0, 0.05, 0.0)  # crossing to the right
    bike = se3_from_xyz_rpy(-0.5, 0.05, -1.2, 0.0, -0.03, 0.0)
    flow = _flow(ego, depth)
    car_m = np.zeros((H, W), bool)
    car_m[20:45, 20:70] = True
    bike_m = np.zeros((H, W), bool)
    bike_m[10:40, 110:130] = True
    flow[:, car_m] = _flow(car, depth)[:, car_m]
    flow[:, bike_m] = _flow(bike, depth)[:, bike_m]
    ex = extract_camera_motions(
        flow, K, depth=4, config=CameraExtractConfig(inlier_threshold_px=0.05)
    )
    assert len(ex) == 3 and ex.stopped_early and "outlier pixel" in ex.stop_reason
    assert rotation_error_deg(ex[0].R, ego[:3, :3]) < 1e-3
    assert direction_error_deg(ex[0].t_unit, ego[:3, 3]) < 1e-2
    for lvl, mask, T in ((ex[1], car_m, car), (ex[2], bike_m, bike)):
        iou = (lvl.mask & mask).sum() / (lvl.mask | mask).sum()
        assert iou > 0.9  # a few object pixels also lie on an ego epipolar line
        assert rotation_error_deg(lvl.R, T[:3, :3]) < 0.5
    assert ex.level_map().shape == (H, W) and ex.n_unexplained_cells >= 0
    with pytest.raises(DegenerateInputError):
        extract_camera_motions(flow, K, np.zeros((H, W)), depth=2)
    with pytest.raises(ValueError, match="depth"):
        extract_camera_motions(flow, K, depth=0)
    # the ego standing still: no epipolar geometry, a clear error (CLI: exit 2)
    with pytest.raises(DegenerateInputError, match="flow is zero"):
        extract_camera_motions(np.zeros((2, H, W)), K, depth=2)


def _run(capsys, *args):
    rc = main(["extract", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_camera_ground_truth_flow_on_the_twin(twin09, capsys, tmp_path):
    gt = twin09.camera_gt(FRAME - 1)
    ids, counts = np.unique(gt.instance_id[gt.moving_mask == 0], return_counts=True)
    assert (counts > 300).sum() >= 2  # two or more moving agents in view
    args = ["--seq", "09", "--frame", str(FRAME), "--modality", "camera", "--depth", "3"]
    rc, out, err = _run(capsys, *args, "--flow", "gt", "--out", str(tmp_path), "--json")
    assert rc == 0, err
    res = json.loads(out)
    levels = res["levels"]
    keys = ("level", "n_cells", "gt_instance", "gt_iou", "rot_err_deg", "t_dir_err_deg")
    print(json.dumps([{k: lv[k] for k in keys} for lv in levels]))
    assert res["modality"] == "camera" and res["pair"] == [FRAME - 1, FRAME] and len(levels) == 3
    ego = levels[0]
    assert ego["gt_instance"] == 0 and ego["gt_iou"] > 0.95
    assert ego["rot_err_deg"] < 0.1 and ego["t_dir_err_deg"] < 1.0
    assert np.asarray(ego["motion"]["T_lidar_2_from_1"]).shape == (4, 4)
    movers = [lv for lv in levels[1:] if lv["gt_moving"] and lv["gt_iou"] > 0.5]
    assert movers, levels
    assert len({lv["gt_instance"] for lv in levels[1:]}) == 2
    h, w = res["image"]["height"], res["image"]["width"]
    for lv in levels:
        png = decode_png((tmp_path / f"level_{lv['level']}.png").read_bytes())
        assert png.shape == (h, w) and (png == 255).sum() == lv["n_cells"]
    assert decode_png((tmp_path / "levels.png").read_bytes()).shape == (h, w, 3)
    assert decode_png((tmp_path / "overlay.png").read_bytes()).shape == (h, w, 3)
    assert (
        json.loads((tmp_path / "extract.json").read_text())["levels"][1]["mask"]
        == levels[1]["mask"]
    )


def test_cli_camera_dis_flow_runs_and_scores(capsys, tmp_path):
    args = ["--seq", "09", "--frame", str(FRAME), "--modality", "camera", "--depth", "2"]
    rc, out, err = _run(capsys, *args, "--flow", "dis", "--out", str(tmp_path), "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert 1 <= len(res["levels"]) <= 2 and res["config"]["inlier_threshold_px"] == 1.0
    assert res["levels"][0]["gt_iou"] > 0.8 and res["levels"][0]["rot_err_deg"] < 1.0


@pytest.mark.numerics
def test_cli_camera_model_flow_takes_the_shipped_camera_networks(capsys, tmp_path):
    from flowcore.camera.network import default_camera_checkpoint_path

    args = ["--seq", "09", "--frame", str(FRAME), "--modality", "camera", "--depth", "2"]
    rc, out, err = _run(capsys, *args, "--flow", "model", "--out", str(tmp_path), "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["flow"] == "model" and res["checkpoint"] == str(default_camera_checkpoint_path())
    assert res["config"]["inlier_threshold_px"] == 1.0
    assert "model flow" in res["image"]["weights"]
    # level 0 is the ego motion: most of the static pixels. Measured (issue 15): IoU 0.745
    # and rotation error 1.99 deg on AVX-512, under ATEN_CPU_CAPABILITY=avx2 and =default,
    # with 1 and 2 threads; IoU 0.635 and 3.43 deg on a real AVX2-only machine (OpenCV's
    # RANSAC dispatches on the CPU itself, which no torch setting emulates). DIS: 0.11 deg.
    assert res["levels"][0]["gt_iou"] > 0.5 and res["levels"][0]["rot_err_deg"] < 6.0


def test_cli_camera_checkpoint_must_be_a_camera_one(capsys, tmp_path):
    from flowcore.train.default import default_checkpoint_path

    args = ["--seq", "09", "--frame", "5", "--modality", "camera", "--flow", "model"]
    rc, out, err = _run(
        capsys, *args, "--checkpoint", str(default_checkpoint_path()), "--out", str(tmp_path)
    )
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert "not a camera checkpoint" in err
    rc, out, err = _run(
        capsys, *args[:-2], "--flow", "dis", "--checkpoint", "x.pt", "--out", str(tmp_path)
    )
    assert rc == 2 and "--checkpoint is for --flow model" in err


def test_cli_camera_text_output(capsys, tmp_path):
    args = ["--seq", "09", "--frame", str(FRAME), "--modality", "camera", "--depth", "1"]
    rc, out, _ = _run(capsys, *args, "--flow", "gt", "--out", str(tmp_path))
    assert rc == 0 and out.startswith(f"pair ({FRAME - 1}, {FRAME}), camera, flow gt")
