"""GET /api/health, /api/sequences, /api/sequences/{seq}, the page and the OpenAPI."""

from __future__ import annotations

from appfixtures import N_FRAMES


def test_health_reports_model_and_cache(client):
    r = client.get("/api/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok"
    assert body["model"]["untrained"] is True and body["model"]["parameters"] > 0
    assert body["cache"]["max_entries"] == 16 and body["cache"]["entries"] == 0


def test_sequences_list_every_twin_the_server_can_open(client):
    listed = client.get("/api/sequences").json()
    assert [s["seq"] for s in listed] == [f"{i:02d}" for i in range(22)]
    assert {"seq": "09", "source": "twin", "frames": N_FRAMES, "current": True} in listed
    others = [s for s in listed if s["seq"] != "09"]
    assert all(s["frames"] is None and not s["current"] and s["source"] == "twin" for s in others)
    d = client.get("/api/sequences/09").json()
    assert d["frames"] == N_FRAMES and d["first_pair_frame"] == 1
    assert {
        "scene_flow",
        "motion_flow",
        "compensated_flow",
        "occlusion_mask",
        "motion_mask",
        "spatial_mask",
    } <= set(d["views"])
    assert {"count", "min_height", "max_height", "mean_intensity", "shadow_height"} <= set(
        d["views"]
    )
    assert client.get("/api/sequences/22").status_code == 404


def test_page_and_static_files_and_openapi(client):
    r = client.get("/")
    assert r.status_code == 200 and "flowviz" in r.text and "/static/app.js" in r.text
    for name in ("app.js", "style.css"):
        assert client.get(f"/static/{name}").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    for p in (
        "/api/health",
        "/api/sequences",
        "/api/sequences/{seq}",
        "/api/sequences/{seq}/frames/{i}/views/{view}.png",
        "/api/sequences/{seq}/frames/{i}/result",
        "/api/sequences/{seq}/trajectory",
        "/api/sequences/{seq}/frames/{i}/boxes",
        "/api/loss-weights",
        "/api/finetune",
        "/api/jobs/{job_id}",
        "/api/extract",
        "/api/current",
    ):
        assert p in paths, p
    assert client.get("/docs").status_code == 200
