"""The shared state: current frame, pair results and their cache, weights, model versions."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from appfixtures import N_FRAMES, make_services

from app.catalogue import UnknownSequence
from app.config import CacheLimits
from app.state import LOSS_WEIGHT_FIELDS, FrameOutOfRange, NoPair


def test_starts_on_frame_1_of_the_served_sequence(state):
    cur = state.current
    assert (cur.seq, cur.frame, cur.playing) == ("09", 1, False)


def test_set_current_validates_and_bumps_the_version(state):
    v = state.current.version
    assert state.set_current(frame=3).version == v + 1
    assert state.set_current(frame=3).version == v + 1  # unchanged: no new version
    with pytest.raises(FrameOutOfRange):
        state.set_current(frame=N_FRAMES)
    with pytest.raises(UnknownSequence):
        state.set_current(seq="../09")
    with pytest.raises(ValueError):
        state.set_current(fps=1000.0)
    assert state.current.frame == 3


def test_step_clamps_to_the_sequence(state):
    state.set_current(frame=N_FRAMES - 1)
    assert state.step(5).frame == N_FRAMES - 1
    assert state.step(-100).frame == 0


def test_frame_zero_has_no_pair(state):
    with pytest.raises(NoPair, match="frame 0"):
        state.pair("09", 0)


def test_pair_is_computed_once_then_cached(state):
    a = state.pair("09", 2)
    b = state.pair("09", 2)
    assert a is b
    assert a.result.index_1 == 1 and a.result.index_2 == 2
    assert state.cache_stats().entries == 1


def test_concurrent_requests_for_one_pair_compute_it_once(state, monkeypatch):
    calls = []
    original = type(state.pipeline()).run_flow  # the network's half of the pipeline

    def counting_run(self, f1, f2, **kwargs):
        calls.append((f1.index, f2.index))
        return original(self, f1, f2, **kwargs)

    monkeypatch.setattr(type(state.pipeline()), "run_flow", counting_run)
    out = []
    threads = [threading.Thread(target=lambda: out.append(state.pair("09", 3))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [(2, 3)]
    assert len({id(e) for e in out}) == 1


def test_cache_holds_at_most_its_entry_limit():
    services = make_services(cache=CacheLimits(max_entries=2, max_mb=512.0))
    s = services.state
    try:
        for i in range(1, N_FRAMES):
            s.pair("09", i)
        assert s.cache_stats().entries == 2
        assert s.cached_pair("09", N_FRAMES - 1) is not None and s.cached_pair("09", 1) is None
    finally:
        services.close()


def test_loss_weights_are_the_lossconfig_weight_fields_and_change_the_losses(state):
    assert (
        set(state.loss_weights()) == set(LOSS_WEIGHT_FIELDS) >= {"w_data", "w_motion", "w_spatial"}
    )
    before = state.pair("09", 1).result
    state.set_loss_weights({"w_data": 0.0})
    after = state.pair("09", 1).result
    assert after is not before
    assert after.losses["total"] != pytest.approx(before.losses["total"])
    np.testing.assert_array_equal(
        after.flow_fw, before.flow_fw
    )  # weights change losses, never the flow
    with pytest.raises(ValueError):
        state.set_loss_weights({"w_data": -1.0})
    with pytest.raises(ValueError, match="unknown"):
        state.set_loss_weights({"bogus": 1.0})


def test_events_reach_listeners_after_the_change(state):
    seen = []
    state.subscribe(lambda e: seen.append((e.kind, e.current.frame)))
    state.set_current(frame=4)
    state.set_loss_weights({"w_motion": 2.0})
    assert seen == [("current", 4), ("weights", 4)]


def test_installing_a_model_bumps_the_version_and_reset_restores_the_loaded_weights(state):
    before = state.pair("09", 1).result.flow_fw
    model, version = state.model_copy()
    with np.errstate(all="ignore"):
        for p in model.parameters():
            p.data.mul_(1.5)
    assert state.install_model(model, based_on_version=version) == version + 1
    changed = state.pair("09", 1).result.flow_fw
    assert not np.allclose(changed, before)
    assert state.install_model(model, based_on_version=version) is None  # stale base: refused
    state.reset_model()
    np.testing.assert_allclose(state.pair("09", 1).result.flow_fw, before, atol=1e-6)
    assert not state.model_info().finetuned


def test_trajectory_chains_known_pairs_and_computes_a_bounded_number(state):
    t = state.trajectory("09")
    assert len(t.estimated.frames) == 1 and t.reference is not None
    t = state.trajectory("09", compute_to=N_FRAMES - 1, max_compute=2)
    assert t.computed_now == 2 and len(t.estimated.frames) == 3
    t = state.trajectory("09", compute_to=N_FRAMES - 1)
    assert t.complete and len(t.estimated.frames) == N_FRAMES
    np.testing.assert_allclose(t.reference.positions[1], [1.0, 0.0, 0.0], atol=1e-9)
    with pytest.raises(FrameOutOfRange):
        state.trajectory("09", compute_to=N_FRAMES)


def test_player_advances_frames_while_playing(state):
    state.set_current(frame=1, fps=30.0)
    seen = threading.Event()
    frames = []

    def on(e):
        frames.append(e.current.frame)
        if len(frames) >= 3:
            seen.set()

    state.subscribe(on)
    state.set_current(playing=True)
    assert seen.wait(timeout=60)
    state.set_current(playing=False)
    assert frames[1:3] == [2, 3]
    assert state.cached_pair("09", 2) is not None
