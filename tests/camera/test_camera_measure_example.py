"""examples/camera_measure.py on one frame: the script that gives docs/camera_pipeline.md's
figures keeps running and its figures stay sane."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "camera_measure.py"


def _load():
    spec = importlib.util.spec_from_file_location("camera_measure", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_measure_one_crossing_frame(twin09):
    mod = _load()
    rec = mod.measure_frame(twin09, 645)
    assert rec["gt_epi_static_median_px"] < 1e-3 and rec["gt_epi_moving_median_px"] > 1.0
    assert rec["gt_refmask_iou"] > 0.9 and rec["gt_rot_err_deg"] < 0.1
    assert rec["dis_epe_median_px"] < 1.0 and rec["dis_rot_err_deg"] < 1.0
    assert rec["extract_movers_iou_gt_0_5"] >= 2
    frames = mod.pick_frames(twin09.poses(), 20)
    assert len(set(frames)) == 20
    poses = twin09.poses()
    for i in frames:  # every picked frame has the ego moving
        assert np.linalg.norm((np.linalg.inv(poses[i + 1]) @ poses[i])[:3, 3]) >= 0.2
