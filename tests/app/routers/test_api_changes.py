"""GET /api/changes: one feed carries every piece of shared state to every client."""

from __future__ import annotations

import time

from app.state import EVENT_KINDS


def _feed(client, after=None, timeout=5.0):
    query = "" if after is None else f"?after={after}&timeout={timeout}"
    r = client.get(f"/api/changes{query}")
    assert r.status_code == 200, r.text
    return r.json()


def test_a_new_client_gets_everything(client, state):
    d = _feed(client)
    assert d["changed"] == list(EVENT_KINDS) and not d["closing"]
    assert d["current"]["seq"] == "09" and d["current"]["frame"] == state.current.frame
    assert d["loss_weights"] == state.loss_weights()
    assert d["finetune_settings"]["steps"] == state.finetune_settings.steps
    assert d["model"]["version"] == 0 and d["job"] is None and d["work"] == []


def test_each_kind_of_change_arrives_with_its_new_value(client, state):
    cursor = _feed(client)["cursor"]
    assert client.put("/api/loss-weights", json={"w_spatial": 0.5}).status_code == 200
    d = _feed(client, cursor)
    assert d["changed"] == ["weights"] and d["loss_weights"]["w_spatial"] == 0.5
    assert d["revisions"]["weights"] == d["cursor"] > cursor
    cursor = d["cursor"]
    assert client.put("/api/finetune/settings", json={"steps": 7}).status_code == 200
    d = _feed(client, cursor)
    assert d["changed"] == ["finetune_settings"] and d["finetune_settings"]["steps"] == 7
    cursor = d["cursor"]
    state.set_current(frame=3)  # as the viewer does
    d = _feed(client, cursor)
    assert d["changed"] == ["current"] and d["current"]["frame"] == 3
    cursor = d["cursor"]
    assert client.post("/api/model/reset").status_code == 200
    d = _feed(client, cursor)
    assert d["changed"] == ["model"] and d["model"]["version"] == 1


def test_finetune_jobs_and_their_model_arrive(client, state):
    cursor = _feed(client)["cursor"]
    job = client.post("/api/finetune", json={"steps": 2, "frame": 2}).json()
    seen: set[str] = set()
    deadline = time.monotonic() + 120
    d = _feed(client)
    while time.monotonic() < deadline:
        d = _feed(client, cursor)
        cursor = d["cursor"]
        seen |= set(d["changed"])
        if d["job"]["state"] in ("done", "failed", "discarded"):
            break
    assert d["job"]["id"] == job["id"] and d["job"]["state"] == "done", d["job"]
    if "model" not in seen:  # the install may come in the same answer or the next
        d = _feed(client, cursor, timeout=2)
        seen |= set(d["changed"])
    assert {"job", "model"} <= seen and d["model"]["version"] == 1 and d["model"]["finetuned"]


def test_trajectory_pairs_are_changes_one_by_one(client, state):
    """Every computed pair is a "work" change (a poll may fold several into one answer)."""
    done: list[int] = []
    unsubscribe = state.subscribe(
        lambda e: e.kind == "work" and done.append(state.work.get(e.job_id).done)
    )
    try:
        cursor = _feed(client)["cursor"]
        client.get("/api/sequences/09/trajectory?compute_to=4")
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            d = _feed(client, cursor)
            cursor = d["cursor"]
            jobs = [j for j in d["work"] if j["kind"] == "trajectory"]
            if jobs and jobs[-1]["state"] == "done":
                break
    finally:
        unsubscribe()
    assert "work" in d["changed"] and jobs[-1]["done"] == 4
    assert done == [1, 2, 3, 4], done


def test_a_poll_waits_and_answers_unchanged_at_its_timeout(client):
    cursor = _feed(client)["cursor"]
    d = _feed(client, cursor, timeout=0.2)
    assert d["changed"] == [] and d["cursor"] == cursor


def test_a_closing_state_ends_the_poll_at_once(client, state):
    cursor = _feed(client)["cursor"]
    state.end_polls()
    d = _feed(client, cursor, timeout=30)
    assert d["closing"] and d["changed"] == []
