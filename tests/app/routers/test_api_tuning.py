"""Loss weights, finetune jobs, the model (reset, save as) and extraction over the API."""

from __future__ import annotations

import time

import pytest


def test_loss_weights_get_put(client):
    w = client.get("/api/loss-weights").json()
    assert {"w_data", "w_motion", "w_spatial"} <= set(w)
    before = client.get("/api/sequences/09/frames/1/result").json()["losses"]["total"]
    r = client.put("/api/loss-weights", json={"w_spatial": 3.0})
    assert r.status_code == 200 and r.json()["w_spatial"] == 3.0
    after = client.get("/api/sequences/09/frames/1/result").json()["losses"]["total"]
    assert after != pytest.approx(before)


@pytest.mark.parametrize(
    "body",
    [{"w_data": -1}, {"w_data": "a"}, {"nope": 1.0}, {"w_data": 1e9}, [], "x", None],
)
def test_bad_loss_weights_are_422(client, body):
    r = client.put("/api/loss-weights", json=body)
    assert r.status_code == 422 and "detail" in r.json()


def test_nan_weights_are_refused(client):
    r = client.put(
        "/api/loss-weights",
        content=b'{"w_data": NaN}',
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 422


def wait_job(client, job_id):
    for _ in range(600):
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["state"] in ("done", "failed", "discarded"):
            return job
        time.sleep(0.05)
    raise AssertionError("job did not finish")


def test_finetune_job_lifecycle(client):
    r = client.post("/api/finetune", json={"steps": 2, "lr": 1e-3, "frame": 2})
    assert r.status_code == 202
    job = wait_job(client, r.json()["id"])
    assert job["state"] == "done" and job["steps_done"] == 2 and job["progress"] == 1.0
    assert (
        job["terms_before"]["total"] is not None
        and job["terms_after"]["total"] != job["terms_before"]["total"]
    )
    assert [c["step"] for c in job["curve"]] == [1.0, 2.0]
    model = client.get("/api/model").json()
    assert model["finetuned"] and model["version"] == 1
    assert client.get("/api/sequences/09/frames/2/result").json()["model_version"] == 1
    assert client.post("/api/model/reset").json()["finetuned"] is False
    assert [j["id"] for j in client.get("/api/jobs").json()] == [job["id"]]


@pytest.mark.parametrize(
    ("body", "status"),
    [
        ({"steps": 0}, 422),
        ({"lr": 1.0}, 422),
        ({"frame": 0}, 409),
        ({"frame": 99}, 404),
        ({"seq": "zz"}, 404),
        ({"x": 1}, 422),
    ],
)
def test_bad_finetune_requests(client, body, status):
    assert client.post("/api/finetune", json=body).status_code == status


def test_unknown_jobs_are_404_and_odd_ids_422(client):
    assert client.get("/api/jobs/ft-999").status_code == 404
    assert client.get("/api/jobs/nope").status_code == 404  # issue 17: the docs say 404
    assert client.get("/api/jobs/..%2F..").status_code in (404, 422)
    assert client.get("/api/jobs/" + "9" * 100).status_code == 422


def test_finetune_settings(client):
    assert (
        client.put("/api/finetune/settings", json={"sigma_cells": 1.5}).json()["sigma_cells"] == 1.5
    )
    assert client.put("/api/finetune/settings", json={"sigma_cells": 99}).status_code == 422


def test_save_as_over_the_api(client, tmp_path):
    target = tmp_path / "tuned.pt"
    r = client.post("/api/model/save", json={"path": str(target)})
    assert r.status_code == 201 and target.is_file()
    again = client.post("/api/model/save", json={"path": str(target)})
    assert again.status_code == 409 and "already exists" in again.json()["detail"]
    assert client.post("/api/model/save", json={"path": str(tmp_path / "x.txt")}).status_code == 422
    outside = client.post("/api/model/save", json={"path": "/elsewhere/a.pt"})
    assert outside.status_code == 422 and "outside the save folder" in outside.json()["detail"]
    empty = client.post("/api/model/save", json={"path": ""})
    assert empty.status_code == 422 and empty.json()["detail"].startswith("give a file name")
    assert client.post("/api/model/save", json={}).status_code == 422


def test_extract_on_the_current_frame_with_the_model_flow(client):
    from flowcore.viz.png import decode_png

    r = client.post("/api/extract", json={"depth": 3})
    assert r.status_code == 200, r.text
    d = r.json()
    assert (d["seq"], d["frame"], d["pair"], d["flow"]) == ("09", 1, [0, 1], "model")
    levels = d["levels"]
    assert 1 <= len(levels) <= 3 and levels[0]["level"] == 0
    assert d["stopped_early"] == (len(levels) < 3) == (d["stop_reason"] is not None)
    lv0 = levels[0]
    assert len(lv0["motion"]["R"]) == 2 and len(lv0["motion"]["t_m"]) == 2
    assert lv0["n_cells"] > 0 and lv0["gt_iou"] is None  # the street has no ground truth
    assert lv0["colour"].startswith("#")
    png = client.get(d["mask_url"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert decode_png(png.content).shape == (64, 64, 3)  # the app tests' 64 x 64 grid
    # memoised on the cached pair: the same answer again
    assert client.post("/api/extract", json={"frame": 1, "depth": 3}).json() == d


def test_extract_with_dis_flow_and_its_mask(client):
    r = client.post("/api/extract", json={"frame": 2, "flow": "dis", "depth": 2})
    assert r.status_code == 200, r.text
    assert r.json()["flow"] == "dis" and r.json()["pair"] == [1, 2]
    url = "/api/sequences/09/frames/2/extract/mask.png?depth=2&flow=dis&cells=occupied"
    assert r.json()["mask_url"] == url
    assert client.get(url).status_code == 200
    ob = client.post("/api/extract", json={"frame": 2, "flow": "dis", "cells": "obstacles"})
    assert ob.status_code == 200 and ob.json()["cells"] == "obstacles"
    assert ob.json()["levels"][0]["n_cells"] <= r.json()["levels"][0]["n_cells"]


@pytest.mark.parametrize(
    ("body", "status", "text"),
    [
        ({"frame": 1, "modality": "camera"}, 404, "no camera images"),  # a lidar-only street
        ({"frame": 1, "flow": "gt"}, 422, "no ground truth"),
        # names the pair of the frame asked for, no CLI flag (issue 17)
        ({"frame": 2, "flow": "gt"}, 422, "flow source 'gt': the pair (1, 2) has no ground"),
        ({"frame": 0}, 409, "no previous frame"),
        ({"frame": 99}, 404, "out of range"),
        ({"frame": 1, "seq": "zz"}, 404, "zz"),
        ({"frame": 1, "depth": 0}, 422, None),
        ({"frame": 1, "depth": 7}, 422, None),
        ({"frame": 1, "flow": "farneback"}, 422, None),
        ({"frame": 1, "cells": "ground"}, 422, None),
        ({"frame": 1, "nope": 1}, 422, None),
    ],
)
def test_bad_extract_requests_are_4xx_json(client, body, status, text):
    r = client.post("/api/extract", json=body)
    assert r.status_code == status, r.text
    if text is not None:
        assert text in str(r.json()["detail"])


def test_extract_mask_png_checks_its_parameters(client):
    base = "/api/sequences/09/frames"
    assert client.get(f"{base}/1/extract/mask.png?depth=9").status_code == 422
    assert client.get(f"{base}/1/extract/mask.png?flow=x").status_code == 422
    assert client.get(f"{base}/0/extract/mask.png").status_code == 409
    assert client.get(f"{base}/99/extract/mask.png").status_code == 404
    assert client.get(f"{base}/1/extract/mask.png?flow=gt").status_code == 422
