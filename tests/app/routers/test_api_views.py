"""What the views' colours mean (GET /api/legend and its colour bars), the occlusion-off
note, the views token, the boxes' drop reasons, finetune phases and loss definitions, and
the extraction's ground-truth scores (issues 17 and 20)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from appfixtures import make_twin_services
from fastapi.testclient import TestClient

from app.main import create_app
from app.views import LEGENDS, view_info
from flowcore.grid.spec import GridSpec
from flowcore.losses import LossConfig
from flowcore.viz import FLOW_FULL_SCALE_CELLS, flow_to_rgb
from flowcore.viz.png import decode_png


def test_every_view_has_a_colour_bar_with_its_unit(client):
    legend = client.get("/api/legend").json()
    detail = client.get("/api/sequences/09").json()
    grid = legend["grid"]
    assert grid["cells"] * grid["cell_m"] == pytest.approx(grid["extent_m"])
    assert "forward" in grid["up"] and "left" in grid["left"]
    for name in detail["views"]:
        info = legend["views"][name]
        assert info["unit"] and info["ticks"] and info["legend"] in LEGENDS
        bar = client.get(f"/api/legend/{info['legend']}.png")
        assert bar.status_code == 200 and decode_png(bar.content).shape[1] == 256
        assert info["ticks"][0]["pos"] == 0.0 and info["ticks"][-1]["pos"] == pytest.approx(1.0)
        if info["kind"] == "mask":
            assert info["zero"] and info["one"] and info["zero"] != info["one"]
    flow = legend["views"]["scene_flow"]
    assert flow["unit"] == "m/frame"
    assert flow["max"] == pytest.approx(FLOW_FULL_SCALE_CELLS * grid["cell_m"])
    assert legend["views"]["count"]["log"] is True
    moving = legend["viewer_points"]["motion mask"]["classes"]
    assert len({c["colour"] for c in moving}) == 3 and "moving" in moving[0]["label"]


def test_the_flow_bar_is_the_views_own_colours():
    from app.views import BAR_PX, _bar

    bar = _bar("flow_magnitude")
    assert bar.shape == (BAR_PX[1], BAR_PX[0], 3)
    full = flow_to_rgb(np.array([[[FLOW_FULL_SCALE_CELLS]], [[0.0]]], np.float32))[0, 0]
    assert (bar[0, -1] == full).all() and (bar[0, 0] == 0).all()


def test_occlusion_off_is_said_not_shown_as_white(client):
    r = client.get("/api/sequences/09/frames/2/result").json()
    assert "occlusion is off" in r["view_notes"]["occlusion_mask"]
    on = view_info(GridSpec(), LossConfig(use_occlusion=True))
    assert "note" not in on["occlusion_mask"]
    assert "one level" in r["losses_definition"]


def test_the_views_token_follows_the_model_not_the_weights_size(client):
    a = client.get("/api/sequences/09/frames/2/result").json()["views_token"]
    client.put("/api/loss-weights", json={"w_motion": 0.5})
    b = client.get("/api/sequences/09/frames/2/result").json()["views_token"]
    assert a == b
    client.post("/api/model/reset")
    c = client.get("/api/sequences/09/frames/2/result").json()["views_token"]
    assert c != a


@pytest.fixture(scope="module")
def twin():
    services = make_twin_services()
    with TestClient(
        create_app(services, viewer_port=None),
        base_url="http://127.0.0.1",
        raise_server_exceptions=False,
    ) as c:
        yield c
    services.close()


def test_boxes_say_which_were_dropped_and_why(twin):
    b = twin.get("/api/sequences/09/frames/20/boxes").json()
    assert b["dropped"], "the small test grid (9.6 m) leaves the twin's boxes off the grid"
    assert len(b["propagated"]) + len(b["dropped"]) == len(b["last"])
    kept = {x["track_id"] for x in b["propagated"]}
    for d in b["dropped"]:
        assert d["reason"] == "off_grid" and "off the grid" in d["detail"]
        assert d["track_id"] not in kept
        assert max(abs(d["centre_lidar"][0]), abs(d["centre_lidar"][1])) >= 4.8


def test_grid_extraction_scores_each_level_against_ground_truth(twin):
    r = twin.post("/api/extract", json={"frame": 20, "flow": "gt", "depth": 2}).json()
    g = r["gt_scores"]
    assert [lv["level"] for lv in g["levels"]] == [lv["level"] for lv in r["levels"]]
    ego = g["levels"][0]
    assert ego["target"] == 0 and ego["recall"] > 0.9 and ego["iou"] > 0.9
    assert g["min_gt"] == 20 and "recall_at_0.5" in g


def test_camera_extraction_scores_the_movers(twin):
    r = twin.post(
        "/api/extract", json={"frame": 168, "flow": "gt", "depth": 3, "modality": "camera"}
    ).json()
    g = r["gt_scores"]
    assert g["n_movers"] >= 1 and g["recall_at_0.5"] == pytest.approx(
        g["n_matched"] / g["n_movers"]
    )
    assert all(0.0 <= lv["recall"] <= 1.0 for lv in g["levels"])


def test_finetune_reports_phases_from_the_first_step(client, state):
    phases: list[tuple[str | None, float]] = []

    def listen(event):
        if event.kind == "job":
            job = state.job(event.job_id)
            phases.append((job.phase, job.progress))

    state.subscribe(listen)
    job = client.post("/api/finetune", json={"frame": 2, "steps": 2}).json()
    assert "pyramid_weights" in job["terms_definition"]
    deadline = time.monotonic() + 120
    while client.get(f"/api/jobs/{job['id']}").json()["state"] not in ("done", "failed"):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    names = [p for p, _ in phases if p]
    assert names[0].startswith("copying") and "loss before" in names
    assert "step 1/2: forward + backward" in names and "step 2/2: loss after" in names
    before_step_1 = [pr for p, pr in phases if p == "step 1/2: forward + backward"]
    assert before_step_1 and 0.0 < before_step_1[0] < 0.5  # moving before a step is done
    progress = [pr for _, pr in phases]
    assert progress == sorted(progress) and progress[-1] == 1.0
