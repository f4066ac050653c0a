"""Trajectory (estimated as far as computed, reference) and the shared current frame."""

from __future__ import annotations

import threading
import time

from appfixtures import N_FRAMES


def test_trajectory_estimated_grows_as_pairs_are_computed(client):
    t = client.get("/api/sequences/09/trajectory").json()
    assert t["frame"] == "lidar_0" and t["estimated"]["frames"] == [0]
    assert len(t["reference"]["positions"]) == N_FRAMES
    client.get("/api/sequences/09/frames/1/result")
    assert client.get("/api/sequences/09/trajectory").json()["estimated"]["frames"] == [0, 1]
    t = client.get(f"/api/sequences/09/trajectory?compute_to={N_FRAMES - 1}&wait=30").json()
    assert t["job"]["state"] == "done" and t["job"]["done"] == t["computed_now"] == N_FRAMES - 2
    assert t["complete"] and len(t["estimated"]["positions"]) == N_FRAMES
    assert (
        client.get(f"/api/sequences/09/trajectory?compute_to={N_FRAMES - 1}").json()["job"] is None
    )
    assert client.get("/api/sequences/09/trajectory?compute_to=999").status_code == 404
    assert client.get("/api/sequences/09/trajectory?compute_to=-1").status_code == 422


def test_put_current_moves_the_frame_and_validates(client, state):
    r = client.put("/api/current", json={"frame": 3})
    assert r.status_code == 200 and r.json()["frame"] == 3 and state.current.frame == 3
    assert client.put("/api/current", json={"step": 1}).json()["frame"] == 4
    assert client.put("/api/current", json={"frame": N_FRAMES}).status_code == 404
    assert client.put("/api/current", json={"seq": "77"}).status_code == 404
    assert client.put("/api/current", json={"frame": "x"}).status_code == 422
    assert client.put("/api/current", json={"bogus": 1}).status_code == 422
    assert client.put("/api/current", json={"fps": 0.0}).status_code == 422
    assert state.current.frame == 4


def test_long_poll_returns_when_the_frame_changes(client, state):
    v = client.get("/api/current").json()["version"]
    threading.Timer(0.3, lambda: state.set_current(frame=2)).start()
    t0 = time.monotonic()
    r = client.get(f"/api/current?after={v}&timeout=10")
    assert r.json()["frame"] == 2 and r.json()["version"] > v
    assert time.monotonic() - t0 < 5


def test_long_poll_times_out_with_the_same_version(client):
    v = client.get("/api/current").json()["version"]
    r = client.get(f"/api/current?after={v}&timeout=0.2")
    assert r.status_code == 200 and r.json()["version"] == v
    assert client.get("/api/current?after=0&timeout=99").status_code == 422
