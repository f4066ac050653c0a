"""The lazy cache: cheap files at open, scans on first access, damaged frames regenerated."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowcore.errors import SequenceNotFoundError
from flowcore.sim import cache
from flowcore.sim.twin import TwinSequence


@pytest.fixture
def twin(tmp_path):
    seq = TwinSequence("04", root=tmp_path)
    calls = []
    render = seq.scenario.render

    def counting(i, **kw):
        calls.append(i)
        return render(i, **kw)

    seq.scenario = _Wrapped(seq.scenario, counting)
    return seq, calls


class _Wrapped:
    """The scenario with a counting ``render`` (Scenario is frozen)."""

    def __init__(self, inner, render):
        self._inner, self.render = inner, render

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def __len__(self):
        return len(self._inner)


def test_open_writes_sequence_files_but_no_scan(twin):
    seq, calls = twin
    lay = seq.layout
    for p in (lay.poses, lay.calib, lay.times, lay.labels, lay.manifest):
        assert p.is_file(), p
    assert not lay.velodyne(0).parent.exists() or not any(lay.velodyne(0).parent.iterdir())
    assert len(seq) == 271 and calls == []


def test_first_access_generates_then_reads(twin):
    seq, calls = twin
    f = seq.frame(3)
    assert calls == [3]
    assert (
        seq.layout.velodyne(3).is_file()
        and seq.layout.gt(3).is_file()
        and seq.layout.marker(3).is_file()
    )
    assert not seq.layout.velodyne(2).exists()
    g = seq.frame(3)
    assert calls == [3]  # from the cache
    assert f.points_lidar.tobytes() == g.points_lidar.tobytes()
    assert np.array_equal(f.gt.points_next_lidar, g.gt.points_next_lidar)
    np.testing.assert_array_equal(f.T_world_from_lidar, seq.poses()[3])
    assert f.timestamp_s == pytest.approx(0.3) and f.gt is not None and len(f.boxes) >= 0


@pytest.mark.parametrize(
    "damage", ["truncate_bin", "truncate_npz", "delete_marker", "corrupt_marker", "stale_version"]
)
def test_half_written_frame_is_regenerated(twin, damage):
    seq, calls = twin
    good = seq.frame(7).points_lidar.tobytes()
    lay = seq.layout
    if damage == "truncate_bin":
        data = lay.velodyne(7).read_bytes()
        lay.velodyne(7).write_bytes(data[: len(data) // 2])
    elif damage == "truncate_npz":
        data = lay.gt(7).read_bytes()
        lay.gt(7).write_bytes(data[:1000])
    elif damage == "delete_marker":
        lay.marker(7).unlink()
    elif damage == "corrupt_marker":
        lay.marker(7).write_bytes(b"{not json")
    else:
        m = json.loads(lay.marker(7).read_bytes())
        m["version"] = "twin-0"
        lay.marker(7).write_text(json.dumps(m))
    assert cache.read_frame(lay, 7) is None
    again = seq.frame(7)
    # a damaged ground truth is found when it is read (the scan alone is read at once)
    assert calls == ([7] if damage == "truncate_npz" else [7, 7])
    assert len(again.gt.instance_id) == len(again.points_lidar)
    assert calls == [7, 7]
    assert again.points_lidar.tobytes() == good
    assert lay.velodyne(7).read_bytes() == good
    assert cache.read_frame(lay, 7) is not None


def test_the_ground_truth_is_read_when_first_asked_for(twin, monkeypatch):
    """A cached frame reads its scan at once and its ground truth (1.7x the scan's bytes)
    only when a field of it is read, once, with the values the render wrote."""
    from flowcore.frame import LazyFrameGT

    seq, calls = twin
    made = seq.frame(5)  # rendered: its ground truth is in memory already
    assert not isinstance(made.gt, LazyFrameGT)
    read = []
    real = cache.read_truth

    def counting(layout, i, n):
        read.append(i)
        return real(layout, i, n)

    monkeypatch.setattr("flowcore.sim.twin.read_truth", counting)
    f = seq.frame(5)
    assert isinstance(f.gt, LazyFrameGT) and not f.gt.is_made and read == []
    np.testing.assert_array_equal(f.gt.points_next_lidar, made.gt.points_next_lidar)
    np.testing.assert_array_equal(f.gt.instance_id, made.gt.instance_id)
    np.testing.assert_array_equal(f.gt.velocity_world, made.gt.velocity_world)
    assert read == [5] and calls == [5]


def test_reopen_reuses_the_sequence_files(tmp_path):
    TwinSequence("04", root=tmp_path)
    lay = cache.TwinLayout(tmp_path, "04")
    stamp = lay.labels.stat().st_mtime_ns
    TwinSequence("04", root=tmp_path)
    assert lay.labels.stat().st_mtime_ns == stamp
    lay.labels.unlink()
    TwinSequence("04", root=tmp_path)
    assert lay.labels.is_file()


def test_bad_ids_and_indices(tmp_path):
    with pytest.raises(SequenceNotFoundError):
        TwinSequence("22", root=tmp_path)
    with pytest.raises(SequenceNotFoundError):
        TwinSequence("ab", root=tmp_path)
    seq = TwinSequence("4", root=tmp_path)
    assert seq.name == "04"
    with pytest.raises(IndexError):
        seq.frame(271)


def test_open_twin_uses_the_cache_dir(tmp_path, monkeypatch):
    from flowcore.sim import open_twin

    monkeypatch.setenv("FLOWVIZ_CACHE", str(tmp_path))
    seq = open_twin("04", seed=2)
    assert seq.root == tmp_path / "twin" / "04-seed2"
    assert (seq.root / "poses" / "04.txt").is_file()
    assert seq.frame(0).gt is not None
