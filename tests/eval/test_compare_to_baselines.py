"""The model row against the baselines, as `flowviz eval` prints it beside the table."""

from __future__ import annotations

from flowcore.eval.rows import compare_to_baselines, format_comparison


def _row(method, are, ate, iou):
    return {"method": method, "are_1e3_deg_per_m": are, "ate_pct": ate, "iou_pct": iou}


def test_ratios_points_and_the_verdict_per_baseline():
    rows = [
        _row("model", 20.0, 5.0, 80.0),
        _row("zero", 40.0, 100.0, 60.0),
        _row("dis", 10.0, 10.0, 82.5),
        _row("kiss_icp", 0.5, 0.05, None),
        {"method": "flow_only", "ate_pct": None},  # no odometry: not compared
    ]
    c = {x["method"]: x for x in compare_to_baselines(rows)}
    assert set(c) == {"zero", "dis", "kiss_icp"}
    assert c["zero"]["are_ratio"] == 0.5 and c["zero"]["ate_ratio"] == 0.05
    assert c["zero"]["iou_points"] == 20.0 and c["zero"]["beats"] is True
    assert c["dis"]["are_ratio"] == 2.0 and c["dis"]["iou_points"] == -2.5
    assert c["dis"]["beats"] is False  # better ATE is not enough
    assert c["kiss_icp"]["ate_ratio"] == 100.0 and c["kiss_icp"]["iou_points"] is None
    text = format_comparison(list(c.values()))
    assert (
        "dis | 2.00x | 0.50x | -2.5 | no" in text and "kiss_icp | 40.00x | 100.00x | - | no" in text
    )


def test_no_model_row_no_comparison():
    assert compare_to_baselines([_row("zero", 1.0, 1.0, 1.0)]) == []
    assert compare_to_baselines([_row("model", 1.0, 1.0, 1.0)]) == []
