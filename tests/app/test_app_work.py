"""Issue 18: long work (trajectory pairs, extractions) runs as queued, cancellable jobs.

The compute gate is held by the test to stand for a long computation: requests that used to
compute inline (and so blocked until the gate opened) must answer while it is held. The
joins below have generous limits; they check that a request answers at all, not how fast.
"""

from __future__ import annotations

import threading

import pytest
from appfixtures import N_FRAMES

from app.work import WorkBusy, WorkQueue

LIMIT_S = 60.0


def _in_thread(fn):
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("r", fn()), daemon=True)
    t.start()
    t.join(LIMIT_S)
    assert not t.is_alive(), "the request did not answer while the compute gate was held"
    return out["r"]


def test_trajectory_answers_at_once_with_a_job_and_many_clients_share_it(client, state):
    url = f"/api/sequences/09/trajectory?compute_to={N_FRAMES - 1}"
    with state.compute_gate:  # a long computation is running
        answers = [_in_thread(lambda: client.get(url)) for _ in range(12)]
        health = _in_thread(lambda: client.get("/api/health"))
        assert health.status_code == 200
    assert all(r.status_code == 200 for r in answers)
    jobs = {r.json()["job"]["id"] for r in answers}
    assert len(jobs) == 1, jobs  # one job, joined by every client
    first = answers[0].json()
    assert first["job"]["state"] in ("queued", "running") and not first["complete"]
    assert first["job"]["total"] == N_FRAMES - 1
    done = client.get(url + "&wait=30").json()
    assert done["complete"] and done["job"]["state"] == "done"
    assert client.get(f"/api/work/{done['job']['id']}").json()["progress"] == 1.0


def test_a_cancelled_trajectory_job_stops_computing(client, state):
    url = f"/api/sequences/09/trajectory?compute_to={N_FRAMES - 1}"
    with state.compute_gate:
        job = _in_thread(lambda: client.get(url)).json()["job"]
        r = client.delete(f"/api/work/{job['id']}")
        assert r.status_code == 200
    final = state.work.wait(job["id"], LIMIT_S)
    assert final.state == "cancelled"
    t = client.get("/api/sequences/09/trajectory").json()
    assert len(t["estimated"]["frames"]) <= 2  # at most the step already running finished
    assert not t["complete"]
    assert client.delete("/api/work/tr-999").status_code == 404


def test_a_job_nobody_asks_about_stops(client, state, monkeypatch):
    import app.state

    monkeypatch.setattr(app.state, "LEASE_S", 0.0)
    with state.compute_gate:
        job = _in_thread(
            lambda: client.get(f"/api/sequences/09/trajectory?compute_to={N_FRAMES - 1}")
        ).json()["job"]
    final = state.work.wait(job["id"], LIMIT_S)
    assert final.state == "cancelled" and "no client" in final.reason
    assert client.get("/api/sequences/09/trajectory").json()["estimated"]["frames"] == [0]


def test_a_model_change_ends_the_job(client, state):
    # other weights: the job's motion table is no longer the served one. (A Reset to the
    # weights the job started with changes nothing: the table is keyed on the weights'
    # hash, issue 17, and the job goes on.)
    model, version = state.model_copy()
    for p in model.parameters():
        p.data.mul_(1.5)
    with state.compute_gate:
        job = _in_thread(
            lambda: client.get(f"/api/sequences/09/trajectory?compute_to={N_FRAMES - 1}")
        ).json()["job"]
        state.install_model(model, based_on_version=version)
    final = state.work.wait(job["id"], LIMIT_S)
    assert final.finished and final.done <= 1


def test_the_queue_is_bounded_and_a_short_job_is_not_stuck_behind_a_long_one():
    q = WorkQueue(max_queued=2)
    steps, order = threading.Semaphore(0), []
    try:

        def long_step(job):
            assert steps.acquire(timeout=LIMIT_S)
            job.done += 1
            order.append(job.id)
            return job.done >= 3

        first = q.submit("trajectory", "09", long_step, total=3)
        while q.get(first.id).state != "running":
            threading.Event().wait(0.01)
        q.submit("trajectory", "09", long_step, total=3)
        out = {}
        short = threading.Thread(
            target=lambda: out.setdefault(
                "r", q.run("extract", "09", lambda: order.append("x") or 7)
            )
        )
        short.start()
        while not any(j.kind == "extract" for j in q.all()):
            threading.Event().wait(0.01)
        with pytest.raises(WorkBusy):  # two queued behind the running one: the limit
            q.submit("trajectory", "09", long_step, total=3)
        for _ in range(6):
            steps.release()
        short.join(LIMIT_S)
        assert out["r"] == 7
        assert order.index("x") == 2, order  # after one step of each long job, not after 6
        with pytest.raises(ZeroDivisionError):  # an extraction's own error reaches its request
            q.run("extract", "09", lambda: 1 / 0)
    finally:
        for _ in range(6):
            steps.release()
        q.close()


def test_extraction_requests_go_through_the_queue(client, state):
    with state.compute_gate:
        pending = threading.Thread(
            target=lambda: client.post("/api/extract", json={"depth": 1}), daemon=True
        )
        pending.start()
        while not any(j.kind == "extract" for j in state.work.all()):
            pending.join(0.05)
        assert _in_thread(lambda: client.get("/api/health")).status_code == 200
    pending.join(LIMIT_S)
    jobs = [j for j in state.work.all() if j.kind == "extract"]
    assert jobs and jobs[0].state == "done"
