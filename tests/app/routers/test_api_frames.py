"""Per-frame resources: view PNGs, the pair result, the boxes; frame 0 has no pair."""

from __future__ import annotations

import numpy as np
import pytest

from app.views import VIEW_NAMES
from flowcore.viz.png import decode_png

PAIR_VIEWS = [
    "scene_flow",
    "motion_flow",
    "compensated_flow",
    "occlusion_mask",
    "motion_mask",
    "spatial_mask",
]
LAYERS = ["count", "min_height", "max_height", "mean_intensity", "shadow_height"]


@pytest.mark.parametrize("view", PAIR_VIEWS + LAYERS)
def test_every_view_is_a_png_of_the_grid(client, view):
    r = client.get(f"/api/sequences/09/frames/2/views/{view}.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = decode_png(r.content)
    assert img.shape == (64, 64, 3)


def test_views_change_with_the_frame(client):
    a = client.get("/api/sequences/09/frames/1/views/count.png").content
    b = client.get("/api/sequences/09/frames/4/views/count.png").content
    assert a != b


def test_png_revalidation_by_etag(client):
    r = client.get("/api/sequences/09/frames/1/views/scene_flow.png")
    again = client.get(
        "/api/sequences/09/frames/1/views/scene_flow.png",
        headers={"If-None-Match": r.headers["etag"]},
    )
    assert again.status_code == 304


def test_legend(client):
    r = client.get("/api/legend/flow.png")
    assert r.status_code == 200 and decode_png(r.content).shape[2] == 4
    assert float(r.headers["x-flow-full-scale-cells"]) > 0
    assert client.get("/api/legend/nope.png").status_code == 404


def test_result_has_transform_losses_metrics_timings(client):
    r = client.get("/api/sequences/09/frames/3/result")
    assert r.status_code == 200
    body = r.json()
    assert body["pair"] == [2, 3]
    T = np.array(body["transform"]["T_2_from_1"])
    assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    assert "total" in body["losses"] and {"data", "motion", "spatial"} <= set(body["losses"])
    assert "iou_pct" in body["metrics"]
    assert {"grid", "inference", "analysis"} <= set(body["timings_ms"])
    ref = np.array(body["reference_T_2_from_1"])
    # T_3_from_2 = inv(P3) P2 = Rz(-0.06) Trans(-1 m) Rz(0.04): the street moves 1 m back, turned by frame 3's yaw
    assert ref[0, 3] == pytest.approx(-np.cos(0.06), abs=1e-9)


def test_frame_zero_says_it_has_no_pair(client):
    for url in ("/result", "/boxes", "/views/scene_flow.png"):
        r = client.get(f"/api/sequences/09/frames/0{url}")
        assert r.status_code == 409 and "no previous frame" in r.json()["detail"]


def test_frame_zero_has_its_grid_layer_views(client):
    """A layer needs one frame (issue 17: count.png and the like answered 409 at frame 0),
    and frame 0's is that frame's own grid: frame 1's layer views show frame 1's."""
    import io

    from PIL import Image

    r0 = client.get("/api/sequences/09/frames/0/views/count.png")
    assert r0.status_code == 200 and r0.headers["content-type"] == "image/png"
    img = np.asarray(Image.open(io.BytesIO(r0.content)))
    assert img.ndim == 3 and img.shape[0] == img.shape[1] and img.std() > 0
    r1 = client.get("/api/sequences/09/frames/1/views/count.png")
    assert r1.status_code == 200 and r1.content != r0.content  # the street moved 1 m


def test_boxes_last_current_propagated(client):
    body = client.get("/api/sequences/09/frames/2/boxes").json()
    assert [len(body[k]) for k in ("last", "current", "propagated")] == [1, 1, 1]
    box = body["current"][0]
    assert box["track_id"] == 7 and box["cls"] == "Car" and len(box["centre_lidar"]) == 3


def test_nan_numbers_become_null_not_invalid_json(client, state, monkeypatch):
    entry = state.pair("09", 1)
    entry.result.losses["total"] = float("nan")
    r = client.get("/api/sequences/09/frames/1/result")
    assert r.status_code == 200 and r.json()["losses"]["total"] is None


def test_view_names_are_a_fixed_set():
    assert "scene_flow" in VIEW_NAMES and "../count" not in VIEW_NAMES
