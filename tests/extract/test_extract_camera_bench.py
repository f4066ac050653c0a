"""``flowviz bench extract --modality camera`` end to end on twin 09 (issue 20): the
adaptive camera extraction with the lidar's depth finds the cars of pair (169, 170) that
the epipolar test alone leaves in the static world (docs/extract.md)."""

from __future__ import annotations

import json

from flowcore.cli import main


def test_camera_bench_with_depth_finds_the_movers_of_one_pair(capsys):
    args = ["bench", "extract", "--seq", "09", "--frames", "170:170", "--modality", "camera"]
    rc = main([*args, "--flow", "gt", "--depth", "4", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    res = json.loads(out.out)
    gt = res["rows"]["gt"]
    # pair (169, 170): an oncoming car and the car ahead (at the ego's speed: zero flow,
    # on its epipolar lines) are movers of >= 100 pixels; the depth test finds both
    assert gt["n_gt_movers"] >= 2
    assert gt["n_matched"] >= 2 and gt["recall_at_0.5"] == gt["n_matched"] / gt["n_gt_movers"]
    assert gt["precision_at_0.5"] >= 0.5
    assert gt["ego_iou_mean"] > 0.9
    assert res["min_gt"] == 100 and res["min_gt_unit"] == "pixels"
