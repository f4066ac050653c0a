"""``flowviz eval --reference-runtime``: the same network twice on the same pairs, the
rows' relative differences against the 2 % tolerance and the flow difference."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from flowcore.eval.runner import evaluate, reference_agreement
from flowcore.model.runtime import RunnerCache

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "app"))
from appfixtures import StreetSequence, small_pipeline  # noqa: E402


def test_agreement_of_rows_within_and_outside_the_tolerance():
    ref = {"are_1e3_deg_per_m": 10.0, "ate_pct": 5.0, "iou_pct": 70.0, "ms_per_pair": 200.0}
    close = {"are_1e3_deg_per_m": 10.1, "ate_pct": 4.95, "iou_pct": 70.0, "ms_per_pair": 100.0}
    out = reference_agreement(close, ref, {"max": 0.2, "sum": 0.3, "n": 3})
    assert out["within_tolerance"] is True
    assert out["relative_difference"]["are_1e3_deg_per_m"] == pytest.approx(0.01)
    assert out["flow_mean_abs_diff_cells"] == pytest.approx(0.1)
    assert out["ratio_reference_over_model_ms"] == pytest.approx(2.0)
    far = {**close, "ate_pct": 5.2}  # 4 % off
    assert reference_agreement(far, ref, {"max": 0, "sum": 0, "n": 1})["within_tolerance"] is False
    none = {"are_1e3_deg_per_m": None, "ate_pct": None, "iou_pct": None}
    assert reference_agreement(none, ref, {"max": 0, "sum": 0, "n": 0})["within_tolerance"] is None


def test_a_reference_run_of_the_same_network_agrees_exactly():
    pipeline = small_pipeline()
    reference = replace(pipeline, runners=RunnerCache())
    out = evaluate(
        StreetSequence(5), pipeline, frames=range(0, 5), progress=False, reference=reference
    )
    names = [r["method"] for r in out["rows"]]
    assert names[:2] == ["model", "model_reference"]
    agree = out["reference_agreement"]
    assert agree["within_tolerance"] is True
    assert agree["flow_max_abs_diff_cells"] == 0.0
    assert agree["reference_runtime"]["runtime"] == "pytorch-eager"


def test_a_different_network_shows_in_the_flow_difference():
    pipeline = small_pipeline()
    other = small_pipeline()
    with torch.no_grad():
        for p in other.model.parameters():
            p.mul_(1.3)
    out = evaluate(StreetSequence(4), pipeline, frames=range(0, 4), progress=False, reference=other)
    assert out["reference_agreement"]["flow_max_abs_diff_cells"] > 0.0


def test_each_pair_is_given_the_scan_before_it_whatever_the_range(monkeypatch):
    """The refinement's walkers read the scan before each pair (flowcore.refine): the eval
    gives frame i-1 to the pair (i, i+1), frame A-1 to the first pair of --frames A:B, and
    nothing to the pair (0, 1); a pair's row does not depend on where the range starts."""
    from flowcore.pipeline import FlowPipeline

    pipeline = replace(small_pipeline(), refine="objects")
    seen = []
    analyse = FlowPipeline.analyse

    def spy(self, flow):
        if flow.refinable:
            g0 = flow.grid_0
            seen.append((flow.frame_1.index, None if g0 is None else g0.layers.copy()))
        return analyse(self, flow)

    monkeypatch.setattr(FlowPipeline, "analyse", spy)
    seq = StreetSequence(5)
    evaluate(seq, pipeline, frames=range(0, 4), progress=False, kiss_icp=False)
    assert [i for i, _ in seen] == [0, 1, 2] and seen[0][1] is None
    whole = dict(seen)
    seen.clear()
    evaluate(seq, pipeline, frames=range(2, 4), progress=False, kiss_icp=False)
    ((i, g0),) = seen
    assert i == 2 and g0 is not None
    torch.testing.assert_close(torch.as_tensor(g0), torch.as_tensor(whole[2]))
    torch.testing.assert_close(
        torch.as_tensor(g0), torch.as_tensor(pipeline.grids(seq.frame(1)).layers)
    )
