"""``flowviz eval --modality camera``: five-point camera odometry rows on twin 09.

Frames 0:6 (five pairs, ~5 m of driving): too short for a devkit segment (100 m), so ARE
and ATE % are null there and the trajectory is checked by its RMSE and per-pair errors.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowcore.cli import main
from flowcore.errors import FlowvizError
from flowcore.eval.camera_runner import evaluate_camera
from flowcore.eval.rows import MethodAccumulator, method_row
from flowcore.frame import Frame, Sequence

# a trained network's numbers, or float kernels: CI also runs these on an emulated AVX2 CPU
pytestmark = pytest.mark.numerics

GRID_ROW_KEYS = set(method_row(MethodAccumulator("x"), {}, with_flow=True))


@pytest.fixture(scope="module")
def camera_json() -> dict:
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(
            [
                "eval",
                "--seq",
                "09",
                "--frames",
                "0:6",
                "--modality",
                "camera",
                "--baselines",
                "--json",
            ]
        )
    assert rc == 0
    text = out.getvalue()
    assert text.count("\n") == 1  # exactly one JSON object on stdout
    return json.loads(text)


def test_rows_have_the_grid_row_keys_and_camera_extras(camera_json):
    rows = {r["method"]: r for r in camera_json["rows"]}
    assert list(rows) == ["camera_model", "camera_model_fc", "camera_dis", "camera_gt_flow"]
    for r in rows.values():
        assert GRID_ROW_KEYS <= r.keys()
        assert r["iou_pct"] is None and r["n_boxes"] is None
        assert r["n_segments"] == 0 and r["are_1e3_deg_per_m"] is None  # 5 m < 100 m
        assert r["ms_per_pair"] >= 0 and r["ms_odometry_per_pair"] > 0
        assert r["n_degenerate_pairs"] == 0
    assert camera_json["modality"] == "camera" and camera_json["n_pairs"] == 5
    assert camera_json["frames"] == [0, 6] and camera_json["source"] == "twin"
    assert camera_json["units"]["epe_static"] == "px"
    from flowcore.camera.network import default_camera_checkpoint_path

    assert camera_json["checkpoint"] == str(default_camera_checkpoint_path())
    assert rows["camera_model"]["flow"] == "model" and rows["camera_dis"]["flow"] == "dis"


def test_the_shipped_camera_networks_give_usable_odometry(camera_json):
    rows = {r["method"]: r for r in camera_json["rows"]}
    model, fc = rows["camera_model"], rows["camera_model_fc"]
    # the same flow in both model rows; five-point odometry of it within 10 cm per ~1 m
    assert model["epe_static"] == fc["epe_static"] and 0.0 < model["epe_static"] < 10.0
    assert model["rpe_m"] < 0.1 and model["rpe_deg"] < 0.5
    assert fc["rpe_m"] > 0.0 and np.isfinite(fc["ate_m"])


def test_ground_truth_flow_beats_dis(camera_json):
    rows = {r["method"]: r for r in camera_json["rows"]}
    dis, gt = rows["camera_dis"], rows["camera_gt_flow"]
    # the ground-truth flow is the reference: zero EPE; DIS is off by a few pixels at most
    assert gt["epe_static"] == 0.0 and gt["epe_moving"] == 0.0
    assert 0.0 < dis["epe_static"] < 10.0
    # odometry from exact flow: sub-millimetre / sub-millidegree per pair; DIS worse
    assert gt["rpe_m"] < 1e-3 and gt["rpe_deg"] < 1e-3
    assert gt["rpe_m"] < dis["rpe_m"] and gt["ate_m"] < dis["ate_m"]
    assert dis["rpe_m"] < 0.05 and dis["rpe_deg"] < 0.1 and dis["ate_m"] < 0.1


def test_without_baselines_no_ground_truth_row(capsys):
    assert main(["eval", "--seq", "09", "--frames", "3:5", "--modality", "camera"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("method |") and "EPE st px" in out
    assert "camera_dis" in out and "camera_model" in out and "camera_gt_flow" not in out


def test_without_a_camera_network_no_model_rows(monkeypatch):
    import flowcore.camera.network as network
    from flowcore.sources import open_sequence

    def none():
        raise FlowvizError("no shipped camera checkpoint in this build")

    monkeypatch.setattr(network, "load_default_camera_network", none)
    out = evaluate_camera(open_sequence("09"), frames=range(3, 5), progress=False)
    assert [r["method"] for r in out["rows"]] == ["camera_dis"] and out["checkpoint"] is None
    assert any("no camera checkpoint" in n for n in out["notes"])


def test_checkpoint_with_camera_modality_must_be_a_camera_checkpoint(tmp_path, capsys):
    from flowcore.train.default import default_checkpoint_path

    argv = ["eval", "--seq", "09", "--modality", "camera", "--checkpoint", str(tmp_path / "a.pt")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "does not exist" in err
    argv[-1] = str(default_checkpoint_path())
    assert main(argv) == 2
    assert "not a camera checkpoint" in capsys.readouterr().err


def test_bad_modality_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--seq", "09", "--modality", "sonar"])
    assert exc.value.code == 2


class _NoCamera(Sequence):
    """Three frames of a lidar-only sequence (no P2, no image)."""

    name = "nocam"

    def __len__(self) -> int:
        return 3

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        T = np.eye(4)
        T[0, 3] = float(i)
        return Frame(i, np.zeros((0, 4), np.float32), T)


def test_a_sequence_without_camera_is_a_flowviz_error():
    with pytest.raises(FlowvizError, match="no camera calibration"):
        evaluate_camera(_NoCamera(), frames=range(0, 3), progress=False)


def test_degenerate_pairs_count_the_identity_motion(monkeypatch):
    import flowcore.eval.camera_runner as runner
    from flowcore.errors import DegenerateInputError
    from flowcore.sources import open_sequence

    def fail(*a, **k):
        raise DegenerateInputError("no essential matrix")

    monkeypatch.setattr(runner, "pair_odometry", fail)
    out = evaluate_camera(open_sequence("09"), frames=range(3, 6), progress=False)
    row = {r["method"]: r for r in out["rows"]}["camera_dis"]
    assert row["n_degenerate_pairs"] == 2
    assert row["moving_iou_pct"] is None  # no mask without a fit
    assert row["rpe_m"] > 0.5  # standing still while the ego drives ~1 m per frame


def test_without_camera_ground_truth_no_gt_row_and_no_epe(monkeypatch):
    import flowcore.eval.camera_runner as runner
    from flowcore.sources import open_sequence

    # a sequence with images but no camera ground truth, as a KITTI root with image_2
    monkeypatch.setattr(runner, "camera_gt_of", lambda seq, index: None)
    out = evaluate_camera(open_sequence("09"), frames=range(3, 5), baselines=True, progress=False)
    assert [r["method"] for r in out["rows"]] == ["camera_model", "camera_model_fc", "camera_dis"]
    row = out["rows"][2]
    assert row["rpe_m"] < 0.05
    assert row["epe_static"] is None and row["moving_iou_pct"] is None
    assert any("no 'camera_gt_flow' row" in n for n in out["notes"])
