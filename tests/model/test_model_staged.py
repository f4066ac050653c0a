"""The network in stages (issue 19): the same flows as the whole-pair call, each grid
encoded once across consecutive pairs, the backward direction only when it is read."""

import threading

import numpy as np
import pytest
import torch

from flowcore.grid.spec import GridSpec
from flowcore.model import ModelConfig
from flowcore.model.staged import Deferred, GridEncodings, StagedPair, weights_version
from flowcore.pipeline import FlowPipeline

CFG = ModelConfig(width_mult=0.25, reduced_field=True)


def _pipeline(tile: int | None) -> FlowPipeline:
    torch.manual_seed(0)
    p = FlowPipeline.untrained(CFG, seed=1, spec=GridSpec(extent_m=14.4, cell_m=0.15))
    p.tile_cells = tile
    p.tile_overlap_cells = 16
    with torch.no_grad():  # the untrained head predicts zero flow: give it some
        for name, w in p.model.decoder.named_parameters():
            if "predict" in name:
                w.normal_(0.0, 0.05)
    return p


def _inputs(seed: int, n: int = 96) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.zeros(1, 5, n, n)
    x[:, :, 20:70, 30:60] = torch.rand(1, 5, 50, 30, generator=g)
    x[:, :, 60:90, 10:40] = torch.rand(1, 5, 30, 30, generator=g)
    return x


class _Grid:
    """Stands in for a GridMap: the cache keys on the object, weakly."""


def _staged(p, x1, x2, tile, enc=None, g1=None, g2=None) -> StagedPair:
    """A :class:`StagedPair` of ``p``'s model, fp32, overlap 16, keyed on g1, g2 in ``enc``."""
    return StagedPair(
        p.model, x1, x2, tile=tile, overlap=16, bf16=False, encodings=enc, grid_1=g1, grid_2=g2
    )


@pytest.mark.parametrize("tile", [None, 64])
def test_staged_flows_equal_the_whole_pair_call(tile):
    p = _pipeline(tile)
    x1, x2 = _inputs(1), _inputs(2)
    fw0, bw0 = p.infer(x1, x2)
    staged = _staged(p, x1, x2, tile)
    fw, bw = staged.forward(), staged.backward()
    assert fw.shape == bw.shape == (1, 2, 96, 96)
    # the same kernels on a different batch: equal up to float32 rounding
    assert torch.allclose(fw, fw0, atol=1e-4) and torch.allclose(bw, bw0, atol=1e-4)
    assert fw.abs().max() > 1e-2 and (fw - bw).abs().max() > 1e-3  # not all zero


def test_a_grid_seen_again_is_not_encoded_again():
    p = _pipeline(64)
    enc = GridEncodings(capacity=4)
    g = [_Grid() for _ in range(3)]
    x = [_inputs(k) for k in range(3)]
    _staged(p, x[0], x[1], 64, enc, g[0], g[1])
    assert (enc.hits, enc.misses) == (0, 2)
    s = _staged(p, x[1], x[2], 64, enc, g[1], g[2])
    assert (enc.hits, enc.misses) == (1, 3)
    fresh = _staged(p, x[1], x[2], 64)
    assert torch.equal(s.forward(), fresh.forward())


def test_changed_weights_or_another_grid_object_are_encoded_afresh():
    p = _pipeline(64)
    enc = GridEncodings(capacity=4)
    g1, g2 = _Grid(), _Grid()
    x1, x2 = _inputs(1), _inputs(2)
    before = _staged(p, x1, x2, 64, enc, g1, g2).forward()
    v = weights_version(p.model)
    with torch.no_grad():
        next(p.model.parameters()).mul_(1.5)  # what an optimiser step does: in place
    assert weights_version(p.model) != v
    after = _staged(p, x1, x2, 64, enc, g1, g2).forward()
    assert enc.hits == 0 and enc.misses == 4
    assert not torch.allclose(before, after)
    # the same frame gridded again is a new object: never confused with the old one
    _staged(p, x1, x2, 64, enc, _Grid(), g2)
    assert enc.hits == 1 and enc.misses == 5


def test_encodings_keep_at_most_capacity_and_drop_dead_grids():
    p = _pipeline(None)
    enc = GridEncodings(capacity=2)
    grids = [_Grid() for _ in range(4)]
    for k in range(3):
        _staged(p, _inputs(k), _inputs(k + 1), None, enc, grids[k], grids[k + 1])
    assert len(enc._entries) <= 2
    del grids
    _staged(p, _inputs(0), _inputs(1), None, enc, _Grid(), _Grid())
    assert len(enc._entries) <= 2


def test_deferred_runs_once_for_concurrent_readers():
    calls = []

    def make():
        calls.append(1)
        return torch.ones(3)

    d = Deferred(make)
    assert not d.done
    out = []
    threads = [threading.Thread(target=lambda: out.append(d.get())) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and d.done and d.elapsed_ms is not None
    assert all(o is out[0] for o in out)


def test_run_flow_defers_the_backward_flow_until_the_analysis():
    from tests.app.appfixtures import SMALL_SPEC, StreetSequence

    seq = StreetSequence()
    p = _pipeline(None)
    p.spec = SMALL_SPEC
    f1, f2 = seq.frame(1), seq.frame(2)
    eager = p.run(f1, f2)
    flow = p.run_flow(f1, f2, defer_backward=True)
    assert not flow.backward.done  # the first image needs only the forward flow
    result = p.analyse(flow)
    assert flow.backward.done and "inference_backward" in result.timings_ms
    np.testing.assert_allclose(result.flow_bw, eager.flow_bw, atol=1e-4)
    np.testing.assert_allclose(result.flow_fw, eager.flow_fw, atol=1e-4)
    assert result.losses["total"] == pytest.approx(eager.losses["total"], rel=1e-3, abs=1e-5)


def test_a_model_built_in_inference_mode_is_never_cached():
    """Its tensors keep no version counter, so a change of its weights could not be seen."""
    with torch.inference_mode():
        p = _pipeline(None)
    enc = GridEncodings()
    g1, g2 = _Grid(), _Grid()
    for _ in range(2):
        _staged(p, _inputs(1), _inputs(2), None, enc, g1, g2)
    assert enc.hits == 0 and len(enc._entries) == 0
