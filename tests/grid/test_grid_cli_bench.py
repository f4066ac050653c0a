"""``flowviz gridmap`` and ``flowviz bench grid``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowcore.bench import grid as bench_grid
from flowcore.cli import main
from flowcore.grid import LAYER_NAMES


def _write_scan(path, points):
    np.ascontiguousarray(points, dtype="<f4").tofile(path)
    return path


def test_gridmap_writes_layers_and_names(tmp_path, capsys):
    pts = np.array(
        [[5.0, 1.0, -1.7, 0.4], [5.0, 1.0, -0.7, 0.6], [40.0, 0.0, -1.7, 0.1]], np.float32
    )
    scan = _write_scan(tmp_path / "000001.bin", pts)
    out = tmp_path / "sub" / "grid.npz"
    assert (
        main(
            [
                "gridmap",
                str(scan),
                "--out",
                str(out),
                "--cell",
                "0.5",
                "--extent",
                "20",
                "--json",
                "--png",
                str(tmp_path / "png"),
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_points"] == 3 and summary["n_points_in_grid"] == 2
    with np.load(out) as z:
        assert z["layers"].dtype == np.float32 and z["layers"].shape == (5, 40, 40)
        assert tuple(z["layer_names"]) == LAYER_NAMES
        assert z["layers"][0].sum() == 2
        assert z["observed"].shape == (40, 40) and z["observed"].any()
        assert float(z["cell_m"]) == 0.5
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == sorted(
        f"{n}.png" for n in LAYER_NAMES
    )


def test_gridmap_default_grid_on_a_real_scan(shared_kitti, tmp_path):
    scan = sorted((shared_kitti / "raw_scans/velodyne_points/data").glob("*.bin"))[0]
    out = tmp_path / "g.npz"
    assert main(["gridmap", str(scan), "--out", str(out)]) == 0
    with np.load(out) as z:
        assert z["layers"].shape == (5, 400, 400)


@pytest.mark.parametrize(
    "content, args, message",
    [
        (b"\x00" * 17, [], "not a multiple of 16"),
        (None, [], "does not exist"),
        (b"\x00" * 16, ["--cell", "0.7"], "not a multiple"),
        (b"\x00" * 16, ["--out-suffix"], "must end in .npz"),
    ],
)
def test_gridmap_bad_input_exits_2_with_one_line(tmp_path, capsys, content, args, message):
    scan = tmp_path / "bad.bin"
    if content is not None:
        scan.write_bytes(content)
    out = tmp_path / ("g.txt" if "--out-suffix" in args else "g.npz")
    args = [a for a in args if a != "--out-suffix"]
    assert main(["gridmap", str(scan), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_synthetic_street_scans_look_like_a_velodyne():
    scans = bench_grid.synthetic_street_scans(2)
    assert len(scans) == 2
    for s in scans:
        assert s.dtype == np.float32 and s.shape[1] == 4 and 100_000 < len(s) < 128_000
        assert np.isclose(s[:, 2].min(), -1.73, atol=1e-3)  # the road
    # the sensor drove 1 m forward: the near face of the car parked at x = 8 m (4.2 m long)
    # is 5.9 m ahead in frame 1 and 4.9 m in frame 2
    for s, expected in zip(scans, (5.9, 4.9), strict=True):
        on_car = (s[:, 1] > 4.7) & (s[:, 1] < 6.3) & (s[:, 2] > -1.5) & (s[:, 0] > 0)
        assert s[on_car, 0].min() == pytest.approx(expected, abs=0.02)


def test_bench_grid_json_keys(monkeypatch, capsys):
    pytest.importorskip("kiss_icp")
    # the synthetic scans keep this fast and independent of the shared data
    monkeypatch.setattr(bench_grid, "shared_data_dir", lambda: None)
    assert main(["bench", "grid", "--json", "--repeats", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in (
        "grid_ms_median",
        "kiss_icp_register_ms_median",
        "ratio_grid_over_kiss",
        "target_ratio",
        "scan",
        "n_points",
    ):
        assert key in result
    assert result["scan"] == "synthetic" and result["target_ratio"] == 0.5
    assert result["ratio_grid_over_kiss"] == pytest.approx(
        result["grid_ms_median"] / result["kiss_icp_register_ms_median"], rel=1e-2
    )
    assert result["target_met"] == (result["ratio_grid_over_kiss"] <= 0.5)
    assert set(result["grid_breakdown_ms"]) == {"ground", "shadow", "cells_and_assembly"}


def test_bench_grid_rejects_zero_repeats():
    with pytest.raises(ValueError, match="repeats"):
        bench_grid.run(repeats=0)
