"""``flowviz bench load`` with tiny counts: viewer clients and REST requests in parallel
while a finetune job runs, with no error, no deadlock and the cache within its limits."""

from __future__ import annotations

from app.bench_load import run
from flowcore.cli import main


def test_load_bench_tiny_run_has_no_errors():
    r = run(clients=2, requests=20, workers=4, finetune_steps=2, frames=4, small=True)
    assert r["errors"] == 0, r["error_examples"]
    assert not r["deadlock"]
    assert r["during_finetune"]["status_counts"] == {"200": 20}
    assert r["after_finetune"]["status_counts"] == {"200": 20}
    assert r["viewer_clients"]["connected"] == 2 and r["viewer_clients"]["errors"] == 0
    assert r["finetune"]["state"] == "done" and r["finetune"]["steps_done"] == 2
    c = r["cache"]
    assert 0 < c["entries"] <= c["max_entries"] and c["mb"] <= c["max_mb"]
    assert (
        r["during_finetune"]["latency_ms"]["p95"] >= r["during_finetune"]["latency_ms"]["p50"] > 0
    )


def test_bench_load_is_registered_and_checks_its_options(capsys):
    assert main(["bench", "load", "--repeats", "3"]) == 2
    assert "bench load takes --clients and --requests" in capsys.readouterr().err
    assert main(["bench", "grid", "--requests", "3"]) == 2
    assert "apply to bench load only" in capsys.readouterr().err
