"""The browser part of ``flowviz bench app``: skipped with a note without Chromium and its
options only for ``bench app`` (the predicate it times against runs in Chromium in
test_app_views_browser.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

import app.bench_browser as bb


def test_without_chromium_it_says_so_and_measures_nothing(monkeypatch):
    monkeypatch.setattr(bb, "CHROMIUM", Path("/nonexistent/chromium"))
    out = bb.run_browser(frames=2)
    assert set(out) == {"skipped"} and "Chromium" in out["skipped"]


def test_browser_options_belong_to_bench_app():
    import argparse

    from flowcore.cli import bench
    from flowcore.errors import FlowvizError

    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    args = p.parse_args(["grid", "--reference-page", "/tmp"])
    with pytest.raises(FlowvizError, match="bench app only"):
        bench.run(args)
