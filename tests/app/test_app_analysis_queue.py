"""The background analyses: newest first, bounded, at a lower OS priority, and playback
that no longer leaves a growing backlog behind it."""

from __future__ import annotations

import os
import sys
import threading
import time

import pytest

from app.analysis_queue import AnalysisQueue, lower_thread_priority


def _blocked_queue(capacity: int):
    """A queue whose worker is held in a first job until ``release`` is set."""
    q = AnalysisQueue(capacity=capacity, nice=0)
    release, started, ran = threading.Event(), threading.Event(), []

    def first() -> None:
        started.set()
        release.wait(10)

    q.submit("first", first)
    assert started.wait(10)
    return q, release, ran


def test_the_newest_runs_first_and_the_oldest_beyond_capacity_is_dropped():
    q, release, ran = _blocked_queue(capacity=3)
    for k in range(5):  # 0 and 1 are dropped: only 2, 3, 4 fit
        q.submit(k, lambda k=k: ran.append(k))
    assert q.pending == 3 and q.dropped == 2
    release.set()
    assert q.idle(10)
    assert ran == [4, 3, 2]
    assert q.done == 4  # the first job and three others
    q.close()


def test_a_job_submitted_again_moves_to_the_front_once():
    q, release, ran = _blocked_queue(capacity=4)
    for k in ("a", "b", "c"):
        q.submit(k, lambda k=k: ran.append(k))
    q.submit("a", lambda: ran.append("a again"))
    assert q.pending == 3 and q.dropped == 0
    release.set()
    assert q.idle(10)
    assert ran == ["a again", "c", "b"]
    q.close()


def test_a_failing_job_is_logged_and_the_worker_goes_on(caplog):
    q = AnalysisQueue(capacity=2, nice=0)
    ran = []

    def bad() -> None:
        raise RuntimeError("boom")

    q.submit("bad", bad)
    assert q.idle(10)
    q.submit("good", lambda: ran.append("good"))
    assert q.idle(10)
    assert ran == ["good"]
    assert "background analysis of 'bad' failed" in caplog.text
    q.close()


def test_close_drops_what_waits_and_refuses_more():
    q, release, ran = _blocked_queue(capacity=4)
    q.submit("x", lambda: ran.append("x"))
    q.close()
    release.set()
    time.sleep(0.2)
    assert ran == [] and q.pending == 0
    assert q.submit("y", lambda: ran.append("y")) is False


def test_a_call_runs_on_the_worker_before_the_background_and_hands_back_its_value():
    q, release, ran = _blocked_queue(capacity=4)
    q.submit("background", lambda: ran.append("background"))
    worker = []

    def asked():
        worker.append(threading.current_thread().name)
        ran.append("asked")
        return 42

    got = []
    caller = threading.Thread(target=lambda: got.append(q.call(asked)))
    caller.start()
    time.sleep(0.1)
    assert got == []  # it waits for the worker, busy with the first job
    release.set()
    caller.join(10)
    assert got == [42] and worker == ["flowviz-analysis"]
    assert q.idle(10) and ran == ["asked", "background"]

    def bad():
        raise KeyError("nope")

    with pytest.raises(KeyError, match="nope"):
        q.call(bad)
    # on the worker itself a call runs at once (a job that asks does not wait for itself)
    nested = []
    q.submit("outer", lambda: nested.append(q.call(lambda: "inner")))
    assert q.idle(10) and nested == ["inner"]
    q.close()
    assert q.call(lambda: "inline") == "inline"  # closed: in the caller's thread


def test_a_request_and_the_background_job_of_one_pair_do_not_wait_for_each_other(state):
    """A client asks for a pair's analysis while its background job is queued behind a slow
    one: the client's analysis runs on the worker, the background job keeps the motion
    after it, and both end."""
    q, release, _ = _blocked_queue(capacity=4)
    state._analyses.close()
    state._analyses = q
    entry = state.pair("09", 2)  # its background job waits behind the blocked one
    got = []
    caller = threading.Thread(target=lambda: got.append(state.analysed(entry)))
    caller.start()
    time.sleep(0.2)
    release.set()
    caller.join(60)
    assert got and got[0].losses
    assert q.idle(60)
    assert 2 in state._motions[state._table_key("09")]
    q.close()


def test_while_throttled_the_worker_rests_after_each_job_and_goes_on_when_it_stops():
    """Playing: after a job the worker rests (here 99x the job's time, at duty 0.01); the
    next job waits for that rest, and runs as soon as playing stops."""
    playing = [True]
    q = AnalysisQueue(capacity=4, nice=0, throttled=lambda: playing[0], duty=0.01)
    ran = []
    q.submit("a", lambda: (time.sleep(0.05), ran.append("a")))
    deadline = time.monotonic() + 10
    while not ran and time.monotonic() < deadline:
        time.sleep(0.01)
    q.submit("b", lambda: ran.append("b"))
    time.sleep(0.5)  # well inside the rest of about 5 s
    assert ran == ["a"]
    playing[0] = False
    assert q.idle(10) and ran == ["a", "b"]
    q.close()


def test_bad_capacity_or_duty_is_refused():
    with pytest.raises(ValueError, match="capacity"):
        AnalysisQueue(capacity=0)
    with pytest.raises(ValueError, match="duty"):
        AnalysisQueue(duty=0.0)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice is Linux's")
def test_the_worker_runs_at_a_lower_priority_than_the_caller():
    mine = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    q = AnalysisQueue(capacity=2, nice=5)
    seen = []
    q.submit("p", lambda: seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id())))
    assert q.idle(10)
    assert seen == [min(mine + 5, 19)]
    # the caller's own thread is untouched
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == mine
    assert lower_thread_priority(0) is False
    q.close()


def test_playing_faster_than_the_analysis_leaves_a_bounded_backlog(state, monkeypatch):
    """Playback at a rate the analysis cannot follow: the analyses waiting stay within the
    queue's capacity, the newest shown pair is analysed, and nothing is computed twice."""
    from flowcore.pipeline import FlowPipeline

    real = FlowPipeline.analyse
    analysed: list[int] = []

    def slow_analyse(self, flow):
        time.sleep(0.3)  # slower than the frames arrive
        analysed.append(flow.frame_2.index)
        return real(self, flow)

    monkeypatch.setattr(FlowPipeline, "analyse", slow_analyse)
    state._analyses.close()
    queue = state._analyses = AnalysisQueue(capacity=2)  # the test twin has 6 frames
    newest = len(state.sequence("09")) - 1
    for i in range(1, newest + 1):  # one a frame, as playing does, faster than 0.3 s
        state.pair("09", i)
        assert queue.pending <= queue.capacity
    assert queue.dropped >= 1
    assert queue.idle(60)
    assert newest in analysed  # the last pair shown was analysed
    assert len(analysed) == len(set(analysed))
