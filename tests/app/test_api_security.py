"""Hostile paths and bodies: every one answers 4xx JSON ``{"detail": ...}``, none reaches a file."""

from __future__ import annotations

import pytest

LONG = "a" * 5000

BAD_GETS = [
    "/api/sequences/..",
    "/api/sequences/%2e%2e/frames/1/result",
    "/api/sequences/..%2F..%2Fetc%2Fpasswd",
    "/api/sequences/..%2F..%2Fetc%2Fpasswd/frames/1/result",
    "/api/sequences/%2Fetc%2Fpasswd/frames/1/result",
    "/api/sequences/%00/frames/1/result",
    "/api/sequences/09%00/frames/1/result",
    f"/api/sequences/{LONG}/frames/1/result",
    f"/api/sequences/{LONG}",
    "/api/sequences/09/frames/-1/result",
    "/api/sequences/09/frames/1e3/result",
    "/api/sequences/09/frames/99999999999999999999999/result",
    "/api/sequences/09/frames/9999/boxes",
    "/api/sequences/09/frames/1/views/..%2F..%2Fapp%2Fmain.py.png",
    "/api/sequences/09/frames/1/views/%2Fetc%2Fpasswd.png",
    "/api/sequences/09/frames/1/views/scene_flow%2F..%2F..%2Fx.png",
    f"/api/sequences/09/frames/1/views/{LONG}.png",
    "/api/sequences/09/frames/1/views/gt_flow%00.png",
    "/api/legend/..%2Fflow.png",
    "/api/jobs/..%2F..%2Fetc%2Fpasswd",
    f"/api/jobs/{LONG}",
    "/api/sequences/09/trajectory?compute_to=abc",
    "/api/current?after=-5",
    "/static/..%2Fapp%2Fmain.py",
    "/static/%2e%2e/%2e%2e/etc/passwd",
    "/api/nope",
    "/etc/passwd",
]


@pytest.mark.parametrize("url", BAD_GETS)
def test_hostile_get_paths_are_4xx_json(client, url):
    r = client.get(url)
    assert 400 <= r.status_code < 500, (url, r.status_code)
    assert r.headers["content-type"].startswith("application/json"), (url, r.text[:80])
    assert "detail" in r.json()


BAD_BODIES = [
    ("PUT", "/api/current", b"{"),
    ("PUT", "/api/current", b'{"frame": 1e400}'),
    ("PUT", "/api/current", b'{"frame": [1]}'),
    ("PUT", "/api/current", b'{"seq": "../../etc"}'),
    ("PUT", "/api/loss-weights", b'{"w_data": Infinity}'),
    ("PUT", "/api/loss-weights", b'{"w_data": -0.5}'),
    ("PUT", "/api/loss-weights", b"\xff\xfe"),
    ("POST", "/api/finetune", b'{"steps": 100000}'),
    ("POST", "/api/finetune", b'{"lr": NaN}'),
    ("POST", "/api/finetune", b'{"seq": "' + b"9" * 1000 + b'"}'),
    ("POST", "/api/model/save", b'{"path": "/etc/cron.d/x.pt"}'),
    ("POST", "/api/model/save", b'{"path": "../../escape.pt"}'),
    ("POST", "/api/model/save", b'{"path": "' + b"a" * 5000 + b'.pt"}'),
    ("POST", "/api/extract", b'{"frame": "1; rm -rf /"}'),
    ("DELETE", "/api/loss-weights", b""),
]


@pytest.mark.parametrize(("method", "url", "body"), BAD_BODIES)
def test_hostile_bodies_are_4xx_json(client, method, url, body, tmp_path):
    r = client.request(method, url, content=body, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500, (url, body[:40], r.status_code, r.text[:200])
    assert "detail" in r.json()
    assert not (tmp_path.parent / "escape.pt").exists()


def test_the_catalogue_is_the_only_way_in(client, state):
    opened = []
    original = state.catalogue._opener
    state.catalogue._opener = lambda seq, root: opened.append(seq) or original(seq, root)
    # every twin 00-21 is listed; anything else never reaches the opener
    for seq in ("22", "../09", "twin-09", "099", "09/..", "%2e"):
        client.get(f"/api/sequences/{seq}")
    assert opened == []
    assert client.get("/api/sequences/10").status_code == 200 and opened == ["10"]
