"""The twin's camera: geometry of the ground truth, flow, determinism, KITTI layout, cache."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from flowcore.conventions import invert_se3
from flowcore.kitti.calib import read_odometry_calib
from flowcore.kitti.images import read_image_sequence, sequence_images
from flowcore.kitti.odometry import KittiOdometrySequence
from flowcore.sim import build
from flowcore.sim.camera import (
    CameraConfig,
    cast_world,
    image_size,
    render_camera,
    scale_matrix,
    scaled_calib,
)
from flowcore.sim.rig import TWIN_CALIB
from flowcore.sim.twin import TwinSequence, write_sequence

SCALE = 0.25  # 310 x 94 px: fast, still textured
CFG = CameraConfig(scale=SCALE)
FRAME = 10  # twin 04: the ego at speed, a moving car and a cyclist in view


@pytest.fixture(scope="module")
def pair(twin04):
    return render_camera(twin04, FRAME, CFG), render_camera(twin04, FRAME + 1, CFG)


def _warp(image_next: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Image t+1 sampled at x + flow(x): image t where the flow is right (bilinear)."""
    h, w = flow.shape[1:]
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx = np.nan_to_num(u + flow[0], nan=-10.0).astype(np.float32)
    my = np.nan_to_num(v + flow[1], nan=-10.0).astype(np.float32)
    return cv2.remap(image_next.astype(np.float32), mx, my, cv2.INTER_LINEAR)


def _abs_err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a.astype(np.float32) - b.astype(np.float32)).mean(axis=2)


def test_image_size_and_scaled_projection():
    assert image_size(1.0) == (1241, 376)
    assert image_size(0.5) == (621, 188)
    assert CFG.size_wh == (310, 94)
    calib = scaled_calib(TWIN_CALIB, 0.5)
    np.testing.assert_allclose(calib.P2, scale_matrix(0.5) @ TWIN_CALIB.P2)
    assert calib.P2[0, 0] == pytest.approx(0.5 * 718.856)
    assert calib.P2[0, 2] == pytest.approx(0.5 * (607.1928 + 0.5) - 0.5)
    # the camera does not move with the scale
    np.testing.assert_allclose(calib.T_cam2_from_lidar, TWIN_CALIB.T_cam2_from_lidar, atol=1e-12)
    for bad in (0.0, -0.5, 1.5, float("nan"), 0.01):
        with pytest.raises(ValueError):
            CameraConfig(scale=bad)


def test_ground_truth_shapes_and_conventions(pair):
    (image, gt), _ = pair
    w, h = CFG.size_wh
    assert image.shape == (h, w, 3) and image.dtype == np.uint8
    assert gt.depth.shape == (h, w) and gt.depth.dtype == np.float32
    assert gt.flow.shape == (2, h, w) and gt.flow.dtype == np.float32
    sky = np.isinf(gt.depth)
    assert 0.01 < sky.mean() < 0.5 and (gt.depth[~sky] > 0).all()
    assert (gt.instance_id[sky] == 0).all() and (gt.moving_mask[sky] == 1).all()
    assert set(np.unique(gt.visible_next)) <= {0, 1} and set(np.unique(gt.moving_mask)) <= {0, 1}
    moving = gt.moving_mask == 0
    assert moving.sum() > 200 and (gt.instance_id[moving] > 0).all()
    assert np.isfinite(gt.flow[:, gt.visible_next == 1]).all()
    # not a flat image: the textures give gradients
    assert np.abs(np.diff(image.astype(np.int16), axis=1)).mean() > 2.0


def test_depth_back_projects_onto_the_mesh(twin04, pair):
    """A pixel's depth through P2's intrinsics and T_cam2_from_lidar lands on a surface:
    a ray cast from the LIDAR origin (another viewpoint) towards it ends there, unless
    something seen only from the lidar is in front (a few percent), and never beyond."""
    (_, gt), _ = pair
    calib = scaled_calib(twin04.calib, SCALE)
    v, u = np.nonzero(np.isfinite(gt.depth))
    pix = np.stack([u, v, np.ones(len(u))]).astype(np.float64)
    p_cam = np.linalg.solve(calib.P2[:, :3], pix) * gt.depth[v, u]
    p_lidar = invert_se3(calib.T_cam2_from_lidar) @ np.vstack([p_cam, np.ones(len(u))])
    T = twin04.T_map_from_lidar[FRAME]
    p_map = (T @ p_lidar)[:3].T
    o = T[:3, 3]
    dist = np.linalg.norm(p_map - o, axis=1)
    dirs = ((p_map - o) / dist[:, None]).astype(np.float32)
    hits = cast_world(twin04, FRAME, twin04.time_s(FRAME), o, dirs, (dist + 1.0).astype(np.float32))
    err = hits.range_m - dist
    on = np.abs(err) < 0.03
    assert on.mean() > 0.93
    assert (err > 0.03).mean() < 1e-3  # never a point in the air
    agent = gt.instance_id[v, u] > 0
    assert agent.sum() > 200 and on[agent].mean() > 0.97  # agents too (posed at the frame time)


def test_gt_flow_warps_the_next_image_onto_this_one(twin04, pair):
    (a, ga), (b, _) = pair
    static = (ga.visible_next == 1) & (ga.moving_mask == 1)
    assert static.mean() > 0.5
    err = _abs_err(_warp(b, ga.flow), a)[static]
    zero = _abs_err(b, a)[static]
    assert err.mean() < 0.35 * zero.mean() and np.median(err) < 1.5
    # moving pixels: their own motion beats the ego motion alone (the static rule)
    moving = (ga.visible_next == 1) & (ga.moving_mask == 0)
    assert moving.sum() > 100
    calib = scaled_calib(twin04.calib, SCALE)
    K = calib.P2[:, :3]
    T_wl = twin04.T_world_from_lidar
    T_next_from_this = invert_se3(T_wl[FRAME + 1]) @ T_wl[FRAME]
    T = calib.T_cam2_from_lidar @ T_next_from_this @ invert_se3(calib.T_cam2_from_lidar)
    v, u = np.nonzero(moving)
    p = np.linalg.solve(K, np.stack([u, v, np.ones(len(u))]).astype(np.float64)) * ga.depth[v, u]
    q = K @ (T[:3, :3] @ p + T[:3, 3:4])
    ego_flow = np.full_like(ga.flow, np.nan)
    ego_flow[0, v, u] = q[0] / q[2] - u
    ego_flow[1, v, u] = q[1] / q[2] - v
    own = _abs_err(_warp(b, ga.flow), a)[moving]
    ego_only = _abs_err(_warp(b, ego_flow), a)[moving]
    assert own.mean() < 0.6 * ego_only.mean()
    assert np.abs(ga.flow[:, moving] - ego_flow[:, moving]).max() > 1.0


def test_occluded_pixels_are_flagged(pair):
    (_, ga), _ = pair
    w, h = CFG.size_wh
    v, u = np.nonzero(np.isfinite(ga.flow[0]))
    tu, tv = u + ga.flow[0, v, u], v + ga.flow[1, v, u]
    inside = (tu >= -0.5) & (tu < w - 0.5) & (tv >= -0.5) & (tv < h - 0.5)
    vis = ga.visible_next[v, u] == 1
    assert not (vis & ~inside).any()  # out of view is never visible
    assert (inside & ~vis).sum() > 20  # some points are hidden in the next frame


def test_rendering_is_bit_identical(twin04, pair):
    (image, gt), _ = pair
    fresh = build.procedural("04", 0)
    render_camera(fresh, 150, CFG)  # other tiles and scenes in between
    again, gt2 = render_camera(fresh, FRAME, CFG)
    assert again.tobytes() == image.tobytes()
    for key in ("depth", "flow", "visible_next", "moving_mask", "instance_id"):
        assert getattr(gt2, key).tobytes() == getattr(gt, key).tobytes(), key


def test_static_points_keep_their_colour(pair):
    """No flicker: a static point seen at a pixel centre in frame t+1 has its colour of t."""
    (a, ga), (b, _) = pair
    h, w = ga.depth.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    tu, tv = u + ga.flow[0], v + ga.flow[1]
    with np.errstate(invalid="ignore"):
        centred = (np.abs(tu - np.round(tu)) < 0.1) & (np.abs(tv - np.round(tv)) < 0.1)
    sel = centred & (ga.visible_next == 1) & (ga.moving_mask == 1)
    assert sel.sum() > 300
    ru = np.clip(np.round(tu[sel]).astype(int), 0, w - 1)
    rv = np.clip(np.round(tv[sel]).astype(int), 0, h - 1)
    diff = np.abs(b[rv, ru].astype(np.int16) - a[sel].astype(np.int16)).max(axis=1)
    assert np.median(diff) <= 1 and np.percentile(diff, 90) <= 4


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("twin04cam")
    write_sequence("04", root, 3, 0, progress=False, camera_scale=SCALE)
    return root


def test_written_images_load_through_the_kitti_reader(written, twin04):
    seq = KittiOdometrySequence(written, "04")
    images = sequence_images(seq)  # flowcore/kitti/images.py: sizes and P2 checked
    assert len(images) == 3 and images.size_wh == CFG.size_wh
    calib = read_odometry_calib(written / "sequences" / "04" / "calib.txt")
    np.testing.assert_allclose(calib.P2, scale_matrix(SCALE) @ TWIN_CALIB.P2, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(calib.T_cam0_from_lidar, TWIN_CALIB.T_cam0_from_lidar, atol=1e-9)
    f = seq.frame(1)
    expected, gt = render_camera(twin04, 1, CFG, last_index=2)
    assert (
        f.image.tobytes() == expected.tobytes() and images.read(1).tobytes() == expected.tobytes()
    )
    np.testing.assert_allclose(f.P2, calib.P2)
    # the scans are those of a lidar-only twin
    assert f.points_lidar.tobytes() == twin04.render(1)[0].tobytes()
    with np.load(written / "sequences" / "04" / "gt" / "camera_000001.npz") as z:
        assert z["flow"].tobytes() == gt.flow.tobytes()
    with np.load(written / "sequences" / "04" / "gt" / "camera_000002.npz") as z:
        assert np.isnan(z["flow"]).all() and not z["visible_next"].any()  # the last frame
    # the labels' 2D boxes are in the scaled image
    w, h = CFG.size_wh
    for line in (written / "sequences" / "04" / "label_02.txt").read_text().splitlines():
        x0, y0, x1, y1 = map(float, line.split()[6:10])
        assert x0 == -1 or (0 <= x0 <= x1 <= w and 0 <= y0 <= y1 <= h)


def test_pykitti_reads_the_images(written):
    pykitti = pytest.importorskip("pykitti")
    data = pykitti.odometry(str(written), "04")
    assert data.get_cam2(2).size == CFG.size_wh
    np.testing.assert_allclose(data.calib.P_rect_20, scale_matrix(SCALE) @ TWIN_CALIB.P2, atol=1e-9)


def test_real_kitti_image_folder_reads_the_same_way(written, tmp_path):
    """A KITTI-style image_2 folder (as KITTI ships it: PNG, 6-digit names) reads alike."""
    folder = tmp_path / "image_2"
    folder.mkdir()
    rgb = np.random.default_rng(0).integers(0, 256, (376, 1241, 3), dtype=np.uint8)
    for i in range(2):
        cv2.imwrite(str(folder / f"{i:06d}.png"), rgb[..., ::-1])
    images = read_image_sequence(folder, P2=TWIN_CALIB.P2, n_frames=2)
    assert images.size_wh == (1241, 376) and images.read(1).tobytes() == rgb.tobytes()


def test_twin_sequence_renders_images_only_when_asked(tmp_path, monkeypatch):
    from flowcore.sim import twin as twin_module

    calls = []
    real = twin_module.render_camera

    def counting(scenario, i, *a, **kw):
        calls.append(i)
        return real(scenario, i, *a, **kw)

    monkeypatch.setattr(twin_module, "render_camera", counting)
    seq = TwinSequence("04", root=tmp_path, camera_scale=SCALE)
    lay = seq.layout
    f = seq.frame(4)
    assert calls == [] and not lay.image_2(4).exists()  # lidar-only use pays nothing
    np.testing.assert_allclose(f.P2, scale_matrix(SCALE) @ TWIN_CALIB.P2)
    image = f.image_2
    assert calls == [4] and image.shape == (94, 310, 3)
    assert (
        lay.image_2(4).is_file() and lay.camera_gt(4).is_file() and lay.camera_marker(4).is_file()
    )
    assert f.image_2.tobytes() == image.tobytes() and calls == [4]  # from the cache
    assert seq.camera_gt(4).depth.shape == (94, 310) and calls == [4]
    # a half-written image is detected and rendered again, never served
    data = lay.image_2(4).read_bytes()
    lay.image_2(4).write_bytes(data[: len(data) // 2])
    assert seq.image(4).tobytes() == image.tobytes() and calls == [4, 4]
    marker = json.loads(lay.camera_marker(4).read_text())
    marker["camera"]["scale"] = 0.3
    lay.camera_marker(4).write_text(json.dumps(marker))
    assert seq.image(4).tobytes() == image.tobytes() and calls == [4, 4, 4]
    # another scale: the calibration follows, the old images go
    other = TwinSequence("04", root=tmp_path, camera_scale=0.3)
    assert not lay.image_2(4).exists()
    P2 = read_odometry_calib(lay.calib).P2
    np.testing.assert_allclose(P2, scale_matrix(0.3) @ TWIN_CALIB.P2)
    assert other.image(4).shape == (113, 372, 3)


def test_simulate_cli_writes_camera_images(tmp_path, capsys):
    from flowcore.cli import main

    argv = ["simulate", "--seq", "04", "--frames", "2", "--out", str(tmp_path), "--json"]
    assert main([*argv, "--camera-scale", str(SCALE)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["camera_scale"] == SCALE and out["image_size_wh"] == [310, 94]
    seq_dir = tmp_path / "sequences" / "04"
    assert sorted(p.name for p in (seq_dir / "image_2").iterdir()) == ["000000.png", "000001.png"]
    assert (seq_dir / "gt" / "camera_000001.npz").is_file()
    assert main([*argv, "--camera-scale", "1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("flowviz simulate:") and "--camera-scale" in err
