"""Issue 18 (app side): hostile pages, DNS rebinding, floods, bad names, fuzzing findings.

Each test drives the app as a hostile client would (TestClient, base URL 127.0.0.1) and
checks the refusal: status, a JSON ``{"detail": ...}`` that says why, and that nothing
changed (no reset, no file written).
"""

from __future__ import annotations

import errno
import json

import pytest
from appfixtures import make_services
from fastapi.testclient import TestClient

from app.main import create_app
from app.security import MAX_BODY_BYTES, GuardPolicy

EVIL = "http://evil.example"


def _finetuned(state) -> None:
    """Mark the served model as changed (what a Reset would throw away)."""
    model, version = state.model_copy()
    assert state.install_model(model, based_on_version=version) is not None


# -- Origin / Referer / Content-Type on writes ---------------------------------------------
def test_a_cross_site_simple_request_cannot_reset_the_model(client, state):
    _finetuned(state)
    before = state.model_version
    r = client.post(
        "/api/model/reset", headers={"Origin": EVIL, "Content-Type": "text/plain"}, content=b"x"
    )
    assert r.status_code == 403 and "cross-origin" in r.json()["detail"]
    r = client.post("/api/model/reset", headers={"Origin": EVIL})
    assert r.status_code == 403
    r = client.post("/api/model/reset", headers={"Referer": f"{EVIL}/page.html"})
    assert r.status_code == 403 and "Referer" in r.json()["detail"]
    r = client.post("/api/model/reset", headers={"Origin": "null"})
    assert r.status_code == 403
    assert state.model_version == before and state.model_info().finetuned


def test_a_same_origin_page_and_a_bare_client_can_write(client, state):
    own = {"Origin": "http://127.0.0.1", "Content-Type": "application/json"}
    assert client.put("/api/current", json={"frame": 2}, headers=own).status_code == 200
    assert (
        client.post("/api/model/reset", headers={"Referer": "http://127.0.0.1/"}).status_code == 200
    )
    assert client.post("/api/model/reset").status_code == 200  # curl: no Origin, no Referer
    # an own-host origin on another port is another origin
    r = client.post("/api/model/reset", headers={"Origin": "http://127.0.0.1:9999"})
    assert r.status_code == 403


@pytest.mark.parametrize(
    "ctype", ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"]
)
def test_writes_take_json_only(client, state, ctype):
    r = client.put("/api/current", content=b'{"frame": 2}', headers={"Content-Type": ctype})
    assert r.status_code == 415 and "application/json" in r.json()["detail"]
    r = client.put("/api/current", content=b'{"frame": 2}', headers={"Content-Type": ""})
    assert r.status_code == 415
    assert state.current.frame != 2
    r = client.put(
        "/api/current",
        content=b'{"frame": 2}',
        headers={"Content-Type": "application/json; charset=utf-8"},
    )
    assert r.status_code == 200 and state.current.frame == 2


# -- Host allow-list (DNS rebinding) ----------------------------------------------------------
@pytest.mark.parametrize(
    "host", ["attacker.example:8000", "attacker.example", "127.0.0.1.evil.example", ""]
)
def test_a_foreign_host_header_is_refused(client, tmp_path, host):
    r = client.post("/api/model/save", json={"path": "rebound.pt"}, headers={"Host": host})
    assert r.status_code == 403 and "not allowed" in r.json()["detail"]
    assert client.get("/api/health", headers={"Host": host}).status_code == 403
    assert not (tmp_path / "rebound.pt").exists()


@pytest.mark.parametrize("host", ["localhost:8000", "127.0.0.1:1", "[::1]:8000", "LOCALHOST"])
def test_loopback_names_are_allowed(client, host):
    assert client.get("/api/health", headers={"Host": host}).status_code == 200


def test_allow_host_widens_the_list(services):
    policy = GuardPolicy.for_bind("127.0.0.1", ("box.lan",))
    with TestClient(create_app(services, policy=policy), base_url="http://box.lan:8000") as c:
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/health", headers={"Host": "other.lan"}).status_code == 403
        assert (
            c.post("/api/model/reset", headers={"Origin": "http://box.lan:8000"}).status_code == 200
        )


# -- token beyond loopback ----------------------------------------------------------------------
def test_a_token_is_required_on_every_request_and_becomes_a_cookie(services, state):
    policy = GuardPolicy.for_bind("0.0.0.0", (), token="s3cret-token")
    app = create_app(services, policy=policy)
    with TestClient(app, base_url="http://127.0.0.1") as c:
        r = c.get("/api/health")
        assert r.status_code == 401 and "token" in r.json()["detail"]
        assert c.get("/api/health?token=wrong").status_code == 401
        assert c.get("/", headers={"Authorization": "Bearer nope"}).status_code == 401
        assert (
            c.get("/api/health", headers={"Authorization": "Bearer s3cret-token"}).status_code
            == 200
        )
        page = c.get("/?token=s3cret-token")
        assert page.status_code == 200
        cookie = page.headers["set-cookie"]
        assert "flowviz_token=s3cret-token" in cookie and "HttpOnly" in cookie
        assert "SameSite=Strict" in cookie
        # the page's own fetches carry the cookie now
        assert c.get("/api/health").status_code == 200
        assert c.put("/api/current", json={"frame": 2}).status_code == 200
    with TestClient(app, base_url="http://127.0.0.1") as fresh:
        assert fresh.put("/api/current", json={"frame": 3}).status_code == 401
    assert state.current.frame == 2


# -- bounded bodies, short errors -------------------------------------------------------------
def test_a_large_body_is_refused_with_413(client, state):
    big = json.dumps({f"k{i}": i for i in range(200_000)}).encode()  # ~3 MB
    assert len(big) > MAX_BODY_BYTES
    r = client.put("/api/loss-weights", content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and "limit" in r.json()["detail"]

    def chunks():  # streamed: no Content-Length
        for i in range(0, len(big), 65536):
            yield big[i : i + 65536]

    r = client.put(
        "/api/loss-weights", content=chunks(), headers={"Content-Type": "application/json"}
    )
    assert r.status_code == 413
    assert client.get("/api/health").status_code == 200


def test_validation_errors_echo_a_short_input_and_a_bounded_list(client):
    body = json.dumps({f"k{i}": "v" * 50 for i in range(2000)}).encode()  # ~130 KB, under the cap
    r = client.put("/api/loss-weights", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422
    assert len(r.content) < 20_000, len(r.content)
    detail = r.json()["detail"]
    assert detail[-1]["type"] == "too_many_errors"
    r = client.post("/api/model/save", json={"path": "x" * 4000 + ".pt", "extra": "y" * 5000})
    assert r.status_code == 422
    for err in r.json()["detail"]:
        assert len(json.dumps(err.get("input"))) < 200


def test_a_body_that_is_not_utf8_is_a_422(client):
    r = client.put(
        "/api/loss-weights",
        content=b'{"w_data": "\xff\xfe"}',
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 422 and "UTF-8" in json.dumps(r.json()["detail"])


# -- Save as --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name",
    [
        "x\n.pt",
        "\\..\\..\\x.pt",
        "a" * 300 + ".pt",
        ".hidden.pt",
        "sp ace.pt",
        "é.pt",
        "sub/.x/a.pt",
    ],
)
def test_save_as_refuses_unsafe_names_with_422(client, tmp_path, name):
    r = client.post("/api/model/save", json={"path": name})
    assert r.status_code == 422, r.text
    assert "safe file name" in json.dumps(r.json()["detail"])
    assert not any(p.suffix == ".pt" for p in tmp_path.rglob("*"))


def test_save_as_on_a_full_disk_is_a_507(client, state, tmp_path, monkeypatch):
    import flowcore.train.checkpoint as ck

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ck, "save_checkpoint", full)
    r = client.post("/api/model/save", json={"path": "full.pt"})
    assert r.status_code == 507 and "disk is full" in r.json()["detail"]
    assert list(tmp_path.iterdir()) == []  # the temp file is gone too


def test_save_as_stops_at_the_quota(tmp_path):
    services = make_services(save_dir=tmp_path, max_saves=2)
    try:
        with TestClient(create_app(services), base_url="http://127.0.0.1") as c:
            assert c.post("/api/model/save", json={"path": "a.pt"}).status_code == 201
            assert c.post("/api/model/save", json={"path": "runs-1.pt"}).status_code == 201
            r = c.post("/api/model/save", json={"path": "c.pt"})
            assert r.status_code == 507 and "limit" in r.json()["detail"]
            assert not (tmp_path / "c.pt").exists()
    finally:
        services.close()


def test_save_as_stops_at_the_size_quota(tmp_path):
    services = make_services(save_dir=tmp_path, max_save_mb=1e-6)
    try:
        with TestClient(create_app(services), base_url="http://127.0.0.1") as c:
            assert c.post("/api/model/save", json={"path": "a.pt"}).status_code == 201
            r = c.post("/api/model/save", json={"path": "b.pt"})
            assert r.status_code == 507 and "MB" in r.json()["detail"]
    finally:
        services.close()


# -- contract details found by schema fuzzing ------------------------------------------------------
def test_sequence_detail_lists_its_404(client):
    spec = client.get("/openapi.json").json()
    assert "404" in spec["paths"]["/api/sequences/{seq}"]["get"]["responses"]


@pytest.mark.parametrize(
    ("url", "body"),
    [
        ("/api/loss-weights", {"w_mask_reg": False}),
        ("/api/loss-weights", {"w_data": "1"}),
        ("/api/finetune/settings", {"steps": "3"}),
        ("/api/finetune/settings", {"steps": True}),
        ("/api/finetune/settings", {"lr": False}),
        ("/api/current", {"playing": 1}),
        ("/api/current", {"frame": "2"}),
    ],
)
def test_numbers_and_bools_are_strict(client, state, url, body):
    weights, current = state.loss_weights(), state.current
    r = client.put(url, json=body)
    assert r.status_code == 422, (body, r.text)
    assert state.loss_weights() == weights and state.current == current


def test_an_int_is_still_a_float(client):
    assert client.put("/api/loss-weights", json={"w_data": 1}).status_code == 200


@pytest.mark.parametrize("lr", [5e-324, 1e-9, 0.0])
def test_finetune_refuses_a_vanishing_lr(client, lr):
    assert client.post("/api/finetune", json={"lr": lr, "steps": 1}).status_code == 422
    assert client.put("/api/finetune/settings", json={"lr": lr}).status_code == 422


@pytest.mark.parametrize(
    ("url", "methods"),
    [
        ("/api/loss-weights", {"GET", "PUT", "OPTIONS"}),
        ("/api/health", {"GET", "OPTIONS"}),
        ("/api/model/save", {"POST", "OPTIONS"}),
        ("/api/sequences/09", {"GET", "OPTIONS"}),
    ],
)
def test_options_and_405_list_every_method_of_the_path(client, url, methods):
    r = client.options(url)
    assert r.status_code == 204
    assert {m.strip() for m in r.headers["allow"].split(",")} == methods
    assert "access-control-allow-origin" not in r.headers
    r = client.delete(url)
    assert r.status_code == 405 and "allowed" in r.json()["detail"]
    assert {m.strip() for m in r.headers["allow"].split(",")} == methods
