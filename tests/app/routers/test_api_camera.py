"""Camera views and the camera extraction over the API, on twin 09 (images at 621 x 188).

Frames 2 and 3 of twin 09: the ego drives straight ahead at ~1 m per frame. ``twin`` has
no camera network (flows dis and gt); ``model_twin`` serves an untrained one (the flow
``model``: plumbing, not accuracy).
"""

from __future__ import annotations

import numpy as np
import pytest
from appfixtures import make_camera_checkpoint, make_twin_services
from fastapi.testclient import TestClient

import app.camera
from app.camera import CAMERA_FLOW_FULL_SCALE_PX, CAMERA_VIEWS
from app.main import create_app
from flowcore.viz import flow_to_rgb
from flowcore.viz.png import decode_png

H, W = 188, 621
BASE = "/api/sequences/09/frames"


@pytest.fixture(scope="module")
def twin_state():
    s = make_twin_services()
    yield s
    s.close()


@pytest.fixture(scope="module")
def twin(twin_state):
    with TestClient(
        create_app(twin_state, viewer_port=None),
        base_url="http://127.0.0.1",
        raise_server_exceptions=False,
    ) as c:
        yield c


@pytest.fixture(scope="module")
def model_twin_state(tmp_path_factory):
    ckpt = make_camera_checkpoint(tmp_path_factory.mktemp("camera") / "camera.pt")
    s = make_twin_services(camera_checkpoint=ckpt)
    yield s
    s.close()


@pytest.fixture(scope="module")
def model_twin(model_twin_state):
    app_ = create_app(model_twin_state, viewer_port=None)
    with TestClient(app_, base_url="http://127.0.0.1", raise_server_exceptions=False) as c:
        yield c


@pytest.fixture(scope="module")
def images_only():
    s = make_twin_services(with_truth=False)
    with TestClient(
        create_app(s, viewer_port=None), base_url="http://127.0.0.1", raise_server_exceptions=False
    ) as c:
        yield c
    s.close()


def _png(client, url) -> np.ndarray:
    r = client.get(url)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    return decode_png(r.content)


def _error(r, status: int, text: str) -> None:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/json")
    assert text in r.json()["detail"]


def test_sequence_detail_lists_the_camera_views(twin, client, images_only):
    d = twin.get("/api/sequences/09").json()
    assert d["camera_views"] == list(CAMERA_VIEWS) and d["camera_flows"] == ["dis", "gt"]
    assert images_only.get("/api/sequences/09").json()["camera_flows"] == ["dis"]
    street = client.get("/api/sequences/09").json()  # the lidar-only street
    assert street["camera_views"] == [] and street["camera_flows"] == []


def test_camera_flows_list_model_first_with_a_camera_network(model_twin, model_twin_state):
    d = model_twin.get("/api/sequences/09").json()
    assert d["camera_flows"] == ["model", "dis", "gt"]  # the default (model) first
    assert model_twin_state.state.camera_network is not None
    assert model_twin_state.camera.default_flow == "model"


def test_model_flow_views_with_a_camera_network(model_twin, model_twin_state):
    from flowcore.camera.flows import camera_pair_flow

    views = {v: _png(model_twin, f"{BASE}/3/camera/{v}.png?flow=model") for v in CAMERA_VIEWS}
    assert all(img.shape == (H, W, 3) for img in views.values())
    seq = model_twin_state.state.sequence("09")
    net = model_twin_state.state.camera_network
    want = camera_pair_flow("model", seq.image(2), seq.image(3), None, network=net)
    np.testing.assert_array_equal(
        views["optical_flow"],
        flow_to_rgb(want.flow, full_scale_cells=CAMERA_FLOW_FULL_SCALE_PX),
    )
    arrays = model_twin_state.camera.arrays(model_twin_state.camera.entry("09", 3, "model"))
    assert arrays.source == "model" and arrays.motion is not None
    assert arrays.motion.shape == (H, W) and ((arrays.motion > 0) & (arrays.motion < 1)).all()
    # the motion mask is the backend's learned one: weighted pixels with m >= 0.5
    np.testing.assert_array_equal(arrays.static, (arrays.weights > 0) & (arrays.motion >= 0.5))
    static = views["motion_mask"][..., 0]
    assert set(np.unique(static)) <= {0, 255}
    np.testing.assert_array_equal(static == 255, arrays.static)
    # no ?flow: the default is the camera network's flow
    r = model_twin.get(f"{BASE}/3/camera/optical_flow.png")
    assert r.status_code == 200 and "-camera-model." in r.headers["etag"]
    np.testing.assert_array_equal(decode_png(r.content), views["optical_flow"])
    assert _png(model_twin, f"{BASE}/3/camera/optical_flow.png?flow=dis").shape == (H, W, 3)


def test_model_flow_without_a_camera_network_is_a_422(twin, twin_state):
    assert twin_state.camera.default_flow == "dis"
    for view in CAMERA_VIEWS:
        r = twin.get(f"{BASE}/3/camera/{view}.png?flow=model")
        _error(r, 422, "no camera network")
    assert "--" not in r.json()["detail"]  # API answers quote no CLI flag


def test_image_view_is_the_current_frame(twin, twin_state):
    img = _png(twin, f"{BASE}/3/camera/image.png")
    assert img.shape == (H, W, 3)
    np.testing.assert_array_equal(img, twin_state.state.sequence("09").image(3))


def test_flow_and_mask_views_of_the_pair(twin, twin_state):
    seq = twin_state.state.sequence("09")
    gt_rgb = _png(twin, f"{BASE}/3/camera/optical_flow.png?flow=gt")
    # the ground-truth view is the twin's flow of frame 2 (-> 3) in the fixed camera scale
    want = flow_to_rgb(seq.camera_gt(2).flow, full_scale_cells=CAMERA_FLOW_FULL_SCALE_PX)
    np.testing.assert_array_equal(gt_rgb, want)
    dis_rgb = _png(twin, f"{BASE}/3/camera/optical_flow.png")
    assert dis_rgb.shape == (H, W, 3) and dis_rgb.max() > 50  # the world flows outwards
    diff = np.abs(dis_rgb.astype(int) - gt_rgb.astype(int)).max(axis=2)
    assert 0 < np.median(diff) < 40  # DIS: close to, not equal to, the ground truth
    for flow in ("gt", "dis"):
        ref = _png(twin, f"{BASE}/3/camera/reference_mask.png?flow={flow}")[..., 0]
        static = _png(twin, f"{BASE}/3/camera/motion_mask.png?flow={flow}")[..., 0]
        assert set(np.unique(static)) <= {0, 255}  # thresholded
        assert ((static == 255) <= (ref >= 127)).all()  # static only where m_ref >= 0.5
        assert (static == 255).mean() > 0.5, flow  # most of the view is static world
    # exact flow: every pixel with a flow lies on its epipolar line
    ref_gt = _png(twin, f"{BASE}/3/camera/reference_mask.png?flow=gt")[..., 0]
    assert (ref_gt == 255).mean() > 0.9


def test_views_are_computed_once_per_pair_and_flow(twin, twin_state, monkeypatch):
    calls = []
    real = app.camera.camera_pair_flow
    monkeypatch.setattr(
        app.camera, "camera_pair_flow", lambda *a, **k: calls.append(a[0]) or real(*a, **k)
    )
    for view in ("optical_flow", "reference_mask", "motion_mask", "optical_flow"):
        _png(twin, f"{BASE}/4/camera/{view}.png")
    assert calls == ["dis"]
    _png(twin, f"{BASE}/4/camera/motion_mask.png?flow=gt")
    assert calls == ["dis", "gt"]
    r = twin.get(f"{BASE}/4/camera/motion_mask.png")
    again = twin.get(
        f"{BASE}/4/camera/motion_mask.png", headers={"If-None-Match": r.headers["etag"]}
    )
    assert again.status_code == 304


def test_camera_view_errors_are_json_4xx(twin, client, images_only):
    _error(twin.get(f"{BASE}/0/camera/image.png"), 409, "no previous frame")
    _error(twin.get(f"{BASE}/0/camera/optical_flow.png"), 409, "no previous frame")
    _error(twin.get(f"{BASE}/2/camera/depth.png"), 404, "unknown camera view")
    _error(twin.get(f"{BASE}/2/camera/scene_flow.png"), 404, "unknown camera view")
    _error(twin.get(f"{BASE}/99999/camera/image.png"), 404, "out of range")
    _error(twin.get("/api/sequences/22/frames/2/camera/image.png"), 404, "unknown sequence")
    assert twin.get(f"{BASE}/2/camera/image.png?flow=lidar").status_code == 422
    _error(client.get(f"{BASE}/2/camera/image.png"), 404, "no camera images")
    _error(images_only.get(f"{BASE}/2/camera/optical_flow.png?flow=gt"), 422, "ground truth")
    assert images_only.get(f"{BASE}/2/camera/optical_flow.png").status_code == 200


def test_camera_extraction_with_ground_truth_flow(twin):
    r = twin.post("/api/extract", json={"modality": "camera", "frame": 3, "flow": "gt"})
    assert r.status_code == 200, r.text
    d = r.json()
    assert (d["modality"], d["flow"], d["cells"], d["pair"]) == ("camera", "gt", None, [2, 3])
    assert d["image"]["width"] == W and d["image"]["height"] == H
    ego = d["levels"][0]
    assert ego["level"] == 0 and ego["gt_instance"] == 0 and ego["gt_iou"] > 0.95
    assert ego["rot_err_deg"] < 0.01 and ego["t_dir_err_deg"] < 0.1
    assert 0.5 < ego["motion"]["scale_m"] < 1.5  # |t| from the poses, ~1 m per frame
    assert len(ego["motion"]["T_lidar_2_from_1"]) == 4
    levels = _png(twin, d["mask_url"])
    assert levels.shape == (H, W, 3) and "modality=camera" in d["mask_url"]
    # the same request again: memoised on the pair's camera entry
    assert (
        twin.post("/api/extract", json={"modality": "camera", "frame": 3, "flow": "gt"}).json() == d
    )


def test_camera_extraction_defaults_to_dis(twin):
    d = twin.post("/api/extract", json={"modality": "camera", "frame": 3, "depth": 1}).json()
    assert d["flow"] == "dis" and len(d["levels"]) == 1
    assert d["levels"][0]["gt_iou"] > 0.8  # scored against the twin's ground truth


@pytest.mark.parametrize(
    ("body", "status", "text"),
    [
        ({"modality": "camera", "frame": 3, "flow": "model"}, 422, "no camera network"),
        ({"modality": "camera", "frame": 0}, 409, "no previous frame"),
        ({"modality": "camera", "frame": 99999}, 404, "out of range"),
        ({"modality": "camera", "frame": 3, "depth": 0}, 422, ""),
    ],
)
def test_bad_camera_extractions_are_4xx_json(twin, body, status, text):
    r = twin.post("/api/extract", json=body)
    assert r.status_code == status, r.text
    assert text in str(r.json()["detail"])


def test_camera_extraction_needs_images_and_truth_for_gt(client, images_only):
    r = client.post("/api/extract", json={"modality": "camera", "frame": 2})
    _error(r, 404, "no camera images")
    r = images_only.post("/api/extract", json={"modality": "camera", "frame": 2, "flow": "gt"})
    _error(r, 422, "ground truth")
    d = images_only.post("/api/extract", json={"modality": "camera", "frame": 2}).json()
    assert d["levels"][0]["gt_iou"] is None  # no camera ground truth to score against


def test_camera_extraction_with_the_camera_network(model_twin):
    body = {"modality": "camera", "frame": 3, "depth": 2}
    r = model_twin.post("/api/extract", json=body)  # default flow: model
    assert r.status_code == 200, r.text
    d = r.json()
    assert (d["modality"], d["flow"], d["pair"]) == ("camera", "model", [2, 3])
    assert 1 <= len(d["levels"]) <= 2 and d["levels"][0]["level"] == 0
    assert d["image"]["width"] == W and d["image"]["height"] == H
    assert "flow=model" in d["mask_url"]
    assert _png(model_twin, d["mask_url"]).shape == (H, W, 3)
    again = model_twin.post("/api/extract", json={**body, "flow": "model"}).json()
    assert again == d
    dis = model_twin.post("/api/extract", json={**body, "flow": "dis"}).json()
    assert dis["flow"] == "dis"


def test_camera_mask_png_checks_its_parameters(twin):
    url = f"{BASE}/3/extract/mask.png?modality=camera"
    _error(twin.get(f"{url}&flow=model"), 422, "no camera network")
    assert twin.get(f"{BASE}/3/extract/mask.png?modality=lidar").status_code == 422
    assert twin.get(f"{BASE}/0/extract/mask.png?modality=camera").status_code == 409
    assert _png(twin, f"{url}&depth=1").shape == (H, W, 3)


def test_openapi_documents_the_camera_routes(twin):
    spec = twin.get("/openapi.json").json()
    op = spec["paths"]["/api/sequences/{seq}/frames/{i}/camera/{view}.png"]["get"]
    assert "image/png" in op["responses"]["200"]["content"]
    assert {"404", "409", "422"} <= set(op["responses"])
    assert {p["name"] for p in op["parameters"]} >= {"seq", "i", "view", "flow"}
    assert "CameraExtractOut" in spec["components"]["schemas"]
    flow = next(p for p in op["parameters"] if p["name"] == "flow")
    assert "model" in str(flow["schema"]) and "camera network" in flow["description"]
    # the descriptions no longer say that no camera network is trained
    assert "trained" not in str(spec).lower().replace("untrained", "")
