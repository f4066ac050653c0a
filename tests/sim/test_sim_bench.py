"""`flowviz bench sim`: the report's shape (timings themselves are not asserted)."""

from __future__ import annotations

import json

import pytest

from flowcore.bench import sim


@pytest.mark.slow
def test_bench_reports_speed_and_realism(capsys, monkeypatch, shared_kitti):
    out = sim.run(repeats=1, frames_per_run=2, realism_frames=2)
    assert out["scans_per_s"] > 0 and out["ratio"] == pytest.approx(out["scans_per_s"] / 10.0)
    assert len(out["ms_per_scan_runs"]) == 1 and out["scans_per_s_single_process"] > 0
    assert out["realism"]["n_real"] == 5 and out["realism"]["n_twin"] == 2
    assert "points_per_scan" in out["realism"]["figures"]
    json.dumps(out)


def test_realism_is_null_with_a_reason_without_shared_data(monkeypatch, tmp_path):
    monkeypatch.setattr("flowcore.paths.shared_data_dir", lambda: None)
    out = sim._realism(1)
    assert out["realism"] is None and "absent" in out["realism_reason"]


def test_bad_arguments():
    with pytest.raises(ValueError):
        sim.run(repeats=0)
