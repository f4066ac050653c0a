"""Issue 19 / 17: a pair's first image without its analysis; the cache keyed on the
weights' hash (a Reset finds earlier results); a loss-weight move re-weights the cached
terms instead of recomputing the pair."""

from __future__ import annotations

import copy
import threading
from dataclasses import replace

import numpy as np
import pytest

from flowcore.pipeline import FlowPipeline


@pytest.fixture
def counted(state, monkeypatch):
    """Counts of FlowPipeline.run_flow and .analyse calls, (first, second) frame index."""
    calls = {"flow": [], "analyse": []}
    run_flow, analyse = FlowPipeline.run_flow, FlowPipeline.analyse

    def counting_flow(self, f1, f2, **kw):
        calls["flow"].append((f1.index, f2.index))
        return run_flow(self, f1, f2, **kw)

    def counting_analyse(self, flow):
        calls["analyse"].append((flow.frame_1.index, flow.frame_2.index))
        return analyse(self, flow)

    monkeypatch.setattr(FlowPipeline, "run_flow", counting_flow)
    monkeypatch.setattr(FlowPipeline, "analyse", counting_analyse)
    return calls


def test_first_image_comes_before_the_analysis(state, monkeypatch):
    release = threading.Event()
    started = threading.Event()
    analyse = FlowPipeline.analyse

    def slow_analyse(self, flow):
        started.set()
        assert release.wait(30), "test never released the analysis"
        return analyse(self, flow)

    monkeypatch.setattr(FlowPipeline, "analyse", slow_analyse)
    entry = state.pair("09", 2)
    png = state.view_png("09", 2, "scene_flow")  # the analysis is blocked: this needs none
    assert png.startswith(b"\x89PNG")
    assert not entry.analysed
    assert started.wait(30)  # and it was started in the background after the flow
    release.set()
    result = state.analysed(entry)
    assert entry.analysed and result.losses and "motion_mask" in result.views()
    np.testing.assert_array_equal(result.flow_fw, entry.flow.flow_fw)


def test_analysis_runs_once_whoever_asks_first(state, counted):
    entry = state.pair("09", 3)
    a = entry.result
    b = state.analysed(state.pair("09", 3))
    assert a.T_2_from_1 is b.T_2_from_1
    assert counted["flow"] == [(2, 3)] and counted["analyse"] == [(2, 3)]
    # analysed, the entry lets go of the frames and the network's tensors
    assert not hasattr(entry.flow, "x1") and entry.flow.grid_2 is a.grid_2


def test_a_weight_change_reweights_the_losses_without_recomputing(state, counted):
    before = state.analysed(state.pair("09", 2))
    state.set_loss_weights({"w_data": 2.0, "w_motion": 0.5})
    after = state.pair("09", 2).result
    assert counted["flow"] == [(1, 2)] and counted["analyse"] == [(1, 2)]  # nothing again
    np.testing.assert_array_equal(after.flow_fw, before.flow_fw)
    assert after.losses["total"] != pytest.approx(before.losses["total"])
    # the same numbers a fresh analysis with the new weights gives
    pipeline = state.pipeline()
    fresh = pipeline.run(state.frame("09", 1), state.frame("09", 2))
    for k, v in fresh.losses.items():
        assert after.losses[k] == pytest.approx(v, rel=1e-5, abs=1e-7), k


def test_the_cache_is_keyed_on_the_weights_not_a_counter(state, counted):
    state.analysed(state.pair("09", 2))
    model, version = state.model_copy()
    assert state.install_model(copy.deepcopy(model), based_on_version=version) == version + 1
    assert state.cached_pair("09", 2) is not None  # same weights: same results
    changed, version = state.model_copy()
    for p in changed.parameters():
        p.data.mul_(1.5)
    state.install_model(changed, based_on_version=version)
    assert state.cached_pair("09", 2) is None  # other weights: computed again when asked
    state.pair("09", 2)
    assert counted["flow"] == [(1, 2), (1, 2)]
    state.reset_model()  # back to the loaded weights: their results are still cached
    assert state.cached_pair("09", 2) is not None
    state.pair("09", 2)
    assert counted["flow"] == [(1, 2), (1, 2)]


def test_the_next_scan_is_gridded_once_the_flow_is_there(state, monkeypatch):
    """Frame 3's grid is started when pair 2's flow is done (not during its network, whose
    two threads it would slow on a 2-core CPU), and pair 3 takes it."""
    events = []
    original_ahead, original_flow = type(state)._grid_ahead, FlowPipeline.run_flow

    def ahead(self, seq, index, pipeline):
        events.append(f"grid {index}")
        return original_ahead(self, seq, index, pipeline)

    def flow(self, *args, **kw):
        out = original_flow(self, *args, **kw)
        events.append("flow")
        return out

    with monkeypatch.context() as m:
        m.setattr(type(state), "_grid_ahead", ahead)
        m.setattr(FlowPipeline, "run_flow", flow)
        state.pair("09", 2)
    assert events == ["flow", "grid 3"]
    with state.lock:
        pending = state._grids.get(("09", 3))
    assert pending is not None
    grid = pending.result(timeout=30)
    grids = []
    original = FlowPipeline.run_flow

    def spy(self, f1, f2, *, grid_1=None, grid_2=None, **kw):
        grids.append((grid_1, grid_2))
        return original(self, f1, f2, grid_1=grid_1, grid_2=grid_2, **kw)

    monkeypatch.setattr(FlowPipeline, "run_flow", spy)
    state.pair("09", 3)
    ((g1, g2),) = grids
    assert g2 is grid and g1 is not None  # both grids made before: neither made again


def test_model_info_says_the_runtime(state):
    info = state.model_info()
    assert info.runtime == "pytorch-eager" and info.precision in ("fp32", "bf16")
    assert info.runtime_fallback is None


def test_analysis_settings_ignore_only_the_weights():
    from app.results import analysis_settings
    from flowcore.losses import LossConfig

    base = LossConfig()
    assert analysis_settings(replace(base, w_data=3.0, w_mask_reg=0.1)) == analysis_settings(base)
    assert analysis_settings(replace(base, occ_alpha1=0.5)) != analysis_settings(base)


def test_the_analysis_reads_the_scan_before_the_pair(state, monkeypatch):
    """The refinement's walkers (flowcore.refine.refine_walkers) read frame index-2: the
    previous pair's first grid where it is cached, else frame index-2 gridded when the
    analysis asks, never before the first image; the pair (0, 1) has none."""
    seen = {}
    analyse = FlowPipeline.analyse

    def spy(self, flow):
        made_before = flow.previous.done
        seen[flow.frame_2.index] = (made_before, flow.grid_0, flow.grid_1)
        return analyse(self, flow)

    monkeypatch.setattr(FlowPipeline, "analyse", spy)
    state.analysed(state.pair("09", 1))
    assert seen[1][1] is None
    state.analysed(state.pair("09", 3))  # a jump: pair (1, 2) is not cached
    made_before, grid_0, _ = seen[3]
    assert not made_before  # made when the analysis asked, not for the first image
    np.testing.assert_array_equal(
        grid_0.layers, state.pipeline().grids(state.frame("09", 1)).layers
    )
    state.analysed(state.pair("09", 4))  # a step: pair (2, 3) is cached
    assert seen[4][1] is seen[3][2]  # its first grid, reused, not made again
