"""``flowviz extract`` end to end: twin 09 with the ground-truth flow, DIS, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowcore.cli import main
from flowcore.grid.gt import rasterise_gt
from flowcore.grid.spec import GridSpec
from flowcore.viz.png import decode_png

SPEC = GridSpec(extent_m=38.4, cell_m=0.15)  # 256 x 256: sized down for a CPU test
# frame 168 = the pair (167, 168): two oncoming cars (instances 65 and 66, 86 and 66
# moving cells on this grid) pass the ego (see docs/extract.md)
FRAME = 168
GRID_ARGS = ["--extent", str(SPEC.extent_m), "--cell", str(SPEC.cell_m)]


def _run(capsys, *args) -> tuple[int, str, str]:
    rc = main(["extract", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture(scope="module")
def twin09():
    from flowcore.sim.twin import open_twin

    return open_twin("09")


def test_twin_ground_truth_flow_recovers_ego_and_two_cars(twin09, capsys, tmp_path):
    gt = rasterise_gt(twin09.frame(FRAME - 1), twin09.frame(FRAME), SPEC)
    moving = (gt.moving_mask == 0) & (gt.valid > 0)
    ids, counts = np.unique(gt.instance_id[moving], return_counts=True)
    assert (counts >= 25).sum() >= 2, dict(zip(ids.tolist(), counts.tolist(), strict=True))

    args = ["--seq", "09", "--frame", str(FRAME), "--modality", "grid", "--depth", "3"]
    rc, out, err = _run(capsys, *args, "--flow", "gt", "--out", str(tmp_path), "--json", *GRID_ARGS)
    assert rc == 0, err
    res = json.loads(out)  # exactly one JSON object on stdout
    levels = res["levels"]
    assert [lv["level"] for lv in levels] == [0, 1, 2] and res["stopped_early"] is False
    assert res["pair"] == [FRAME - 1, FRAME] and res["flow"] == "gt"
    assert levels[0]["gt_instance"] == 0 and levels[0]["gt_iou"] > 0.9
    assert levels[0]["t_err_m"] < 0.01 and levels[0]["yaw_err_deg"] < 0.05
    cars = {lv["gt_instance"] for lv in levels[1:]}
    assert len(cars) == 2 and 0 not in cars
    for lv in levels[1:]:
        assert lv["gt_iou"] > 0.5 and lv["gt_moving"] is True
        assert lv["centroid_err_m"] < 0.05
    for lv in levels:
        m = lv["motion"]
        assert np.asarray(m["R"]).shape == (2, 2) and len(m["t_m"]) == 2
        png = decode_png((tmp_path / f"level_{lv['level']}.png").read_bytes())
        assert png.shape == SPEC.shape and lv["mask"].endswith(f"level_{lv['level']}.png")
        assert (png == 255).sum() == lv["n_cells"]
    assert (
        sum(lv["n_cells"] for lv in levels) + res["n_unexplained_cells"] == res["n_weighted_cells"]
    )
    assert decode_png((tmp_path / "levels.png").read_bytes()).shape == (*SPEC.shape, 3)
    assert (
        json.loads((tmp_path / "extract.json").read_text())["levels"][1]["mask"]
        == levels[1]["mask"]
    )


def test_twin_dis_flow_runs_and_scores(twin09, capsys, tmp_path):
    args = ["--seq", "09", "--frame", str(FRAME), "--depth", "2", "--flow", "dis"]
    rc, out, err = _run(capsys, *args, "--out", str(tmp_path), "--json", *GRID_ARGS)
    assert rc == 0, err
    res = json.loads(out)
    assert 1 <= len(res["levels"]) <= 2
    assert res["levels"][0]["gt_iou"] is not None and res["levels"][0]["t_err_m"] < 0.2


def test_camera_model_flow_without_a_camera_checkpoint_is_one_line(capsys, tmp_path, monkeypatch):
    import flowcore.camera.network as network
    from flowcore.errors import FlowvizError

    def none():
        raise FlowvizError(
            "camera.pt: no shipped camera checkpoint in this build; pass --checkpoint"
        )

    monkeypatch.setattr(network, "default_camera_checkpoint_path", none)
    rc, out, err = _run(
        capsys, "--seq", "09", "--frame", "1", "--modality", "camera", "--out", str(tmp_path)
    )
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "no shipped camera checkpoint" in err and "--checkpoint" in err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--frame", "1", "--depth", "0"], "--depth 0"),
        (["--frame", "0"], "--frame 0"),
        (["--frame", "1", "--extent", "10", "--cell", "0.3"], "--extent/--cell"),
        (["--frame", "1", "--threshold", "-1"], "--threshold"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(capsys, tmp_path, extra, message):
    rc, out, err = _run(capsys, "--seq", "09", "--out", str(tmp_path), "--flow", "gt", *extra)
    assert rc == 2 and out == "" and message in err and err.count("\n") == 1


def test_unknown_twin_is_exit_2(capsys, tmp_path):
    rc, _, err = _run(capsys, "--seq", "77", "--frame", "1", "--out", str(tmp_path))
    assert rc == 2 and "77" in err


def test_bench_extract_json_on_two_frames(twin09, capsys):
    """``flowviz bench extract --json`` (issue 20): one JSON object with recall and
    precision per flow source, the ground truth as the upper bound, the environment."""
    args = ["bench", "extract", "--seq", "09", "--frames", "160:168:8", "--modality", "grid"]
    args += ["--flow", "gt,dis", "--depth", "3", "--json", *GRID_ARGS]
    rc = main(args)
    out = capsys.readouterr()
    assert rc == 0, out.err
    res = json.loads(out.out)
    assert res["frames"] == [160, 168] and res["n_pairs"] == 2
    assert set(res["recall_at_0.5"]) == {"gt", "dis"} and res["upper_bound"] == "gt"
    for key in ("cpu_capability", "bf16", "runtime", "precision", "threads", "torch_version"):
        assert key in res
    gt = res["rows"]["gt"]
    # frame 168 holds the two oncoming cars that the ground-truth flow extracts
    assert gt["n_gt_movers"] >= 2 and gt["recall_at_0.5"] >= 0.5
    assert res["recall_at_0.5"]["gt"] == gt["recall_at_0.5"]
    assert 0.0 <= res["recall_at_0.5"]["dis"] <= 1.0
    assert gt["ego_iou_mean"] > 0.9 and gt["ms_per_frame"] > 0
    assert [f["frame"] for f in gt["per_frame"]] == [160, 168]


def test_bench_extract_rejects_bad_frames_and_sources(capsys):
    assert main(["bench", "extract", "--seq", "09", "--frames", "5:1", "--json"]) == 2
    assert "--frames" in capsys.readouterr().err
    args = ["bench", "extract", "--seq", "09", "--frames", "1:2", "--flow", "teacher"]
    assert main([*args, "--modality", "camera"]) == 2  # the teacher is a grid flow
    assert "teacher" in capsys.readouterr().err
