"""The precomputed sample store (flowcore.train.store): the samples are the step's own,
keyed on the config, and a run reads them instead of preparing batches."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from toy_sequence import ToySequence  # noqa: E402

from flowcore.train.config import TeacherTrainConfig, load_train_config  # noqa: E402
from flowcore.train.data import PairSource, epoch_pair_index  # noqa: E402
from flowcore.train.loop import train  # noqa: E402
from flowcore.train.store import SampleStore, build_store, store_key  # noqa: E402

TINY = Path(__file__).with_name("tiny.yaml")


def _config(crop=64, teacher=False):
    cfg = load_train_config(TINY)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, crop_cells=crop))
    if teacher:
        cfg = dataclasses.replace(cfg, teacher=TeacherTrainConfig(enabled=True, margin_cells=8))
    return cfg


def _source(cfg):
    return PairSource(
        cfg.data, cfg.grid, augment=cfg.augment, teacher=cfg.teacher, sequences=[ToySequence(6)]
    )


def test_a_stored_sample_is_the_sample_the_step_would_draw(tmp_path, monkeypatch):
    monkeypatch.setenv("FLOWVIZ_CACHE", str(tmp_path / "cache"))
    cfg = _config(teacher=True)
    src = _source(cfg)
    store = build_store(cfg, samples_per_pair=2, root=tmp_path / "s", source=src, progress=False)
    assert len(store) == 2 * len(src) == 10
    for s in (0, 7):
        pair, aug, origin = src.draw(s, cfg.run.seed)
        want = src.sample(pair, aug, crop_origin=origin, with_teacher=True)
        got = store.item(s)
        assert [g.shape for g in got] == [w.shape for w in want]
        for g, w in zip(got[:2], want[:2], strict=True):  # layers: float16 rounding only
            np.testing.assert_allclose(g, w, rtol=1e-3, atol=1e-4)
        np.testing.assert_array_equal(got[2], want[2])  # occupancy survives float16
        np.testing.assert_array_equal(got[3], want[3])
        np.testing.assert_allclose(got[4], want[4], rtol=1e-3, atol=2e-2)  # flow, cells
        np.testing.assert_allclose(got[5], want[5], atol=0.5 / 255 + 1e-6)  # confidence
    meta = json.loads((store.root / "index.json").read_text())
    assert meta["samples"][7]["pair"] == list(src.pairs[src.draw(7, cfg.run.seed)[0]])


def test_batches_visit_every_stored_sample_once_per_epoch(tmp_path):
    cfg = _config()
    store = build_store(cfg, samples_per_pair=1, root=tmp_path, source=_source(cfg), progress=False)
    n = len(store)
    seen = [epoch_pair_index(p, n, 0) for p in range(n)]
    assert sorted(seen) == list(range(n))
    b = store.batch(1, batch_size=2, seed=0)
    assert [tuple(t.shape) for t in b] == [(2, 5, 64, 64)] * 2 + [(2, 1, 64, 64)] * 2
    first = store.item(epoch_pair_index(2, n, 0))[0]
    assert torch.equal(b[0][0], torch.from_numpy(first))
    with pytest.raises(ValueError, match="no teacher labels"):
        store.batch(0, batch_size=1, with_teacher=True)


def test_the_key_follows_the_config_and_a_finished_store_is_reused(tmp_path):
    cfg = _config()
    other = dataclasses.replace(cfg, augment=dataclasses.replace(cfg.augment, rotation_deg=3.0))
    assert store_key(cfg, 5) != store_key(other, 5) != store_key(cfg, 6)
    same = dataclasses.replace(
        cfg, data=dataclasses.replace(cfg.data, precompute_samples_per_pair=3)
    )
    assert store_key(cfg, 5) == store_key(same, 5)  # the count enters as n_samples
    a = build_store(cfg, samples_per_pair=1, root=tmp_path, source=_source(cfg), progress=False)
    stamp = (a.root / "g1.bin").stat().st_mtime_ns
    b = build_store(cfg, samples_per_pair=1, root=tmp_path, source=_source(cfg), progress=False)
    assert b.root == a.root and (b.root / "g1.bin").stat().st_mtime_ns == stamp
    assert not list(tmp_path.glob(".*tmp*"))  # nothing half-written left behind


def test_an_interrupted_build_leaves_no_store(tmp_path, monkeypatch):
    cfg = _config()
    src = _source(cfg)
    calls = {"n": 0}
    real = src.sample

    def failing(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(src, "sample", failing)
    with pytest.raises(KeyboardInterrupt):
        build_store(cfg, samples_per_pair=1, root=tmp_path, source=src, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_bad_store_settings_are_refused(tmp_path):
    cfg = _config()
    with pytest.raises(ValueError, match="samples_per_pair"):
        build_store(cfg, samples_per_pair=0, root=tmp_path, source=_source(cfg))
    whole = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, crop_cells=None))
    with pytest.raises(ValueError, match="crop_cells"):
        build_store(whole, samples_per_pair=1, root=tmp_path, source=_source(whole))
    with pytest.raises(ValueError, match="precompute_samples_per_pair"):
        dataclasses.replace(cfg.data, precompute_samples_per_pair=-1)


def test_a_run_with_the_store_trains_on_its_samples(tmp_path, monkeypatch):
    """With ``data.precompute_samples_per_pair`` a run builds the store under the cache and
    its steps read it: the source prepares each sample once, at the build, never in a step."""
    monkeypatch.setenv("FLOWVIZ_CACHE", str(tmp_path / "cache"))
    cfg = _config(crop=64)
    stored = dataclasses.replace(
        cfg, data=dataclasses.replace(cfg.data, precompute_samples_per_pair=4)
    )
    src = _source(stored)
    calls = {"n": 0}
    real = src.sample

    def counting(*a, **k):
        calls["n"] += 1
        return real(*a, **k)

    monkeypatch.setattr(src, "sample", counting)
    train(stored, tmp_path / "a", steps=3, progress=False, source=src)
    assert calls["n"] == 4 * len(src) == 20  # the build only
    (root,) = (tmp_path / "cache" / "train_store").iterdir()
    assert len(SampleStore(root)) == 20
    log = [json.loads(x) for x in (tmp_path / "a" / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 3 and all(np.isfinite(r["loss"]) for r in log)
    train(stored, tmp_path / "b", steps=1, progress=False, source=src)
    assert calls["n"] == 20  # a second run reuses the finished store


def test_both_directions_in_one_pass_give_the_two_passes_step(tmp_path):
    """One pass of 2B pairs is the two passes of B: same losses, same weights after a step."""
    import torch as _torch

    from flowcore.train.checkpoint import load_checkpoint

    cfg = _config(crop=64)
    runs = {}
    for one_pass in (True, False):
        c = dataclasses.replace(
            cfg, run=dataclasses.replace(cfg.run, directions_in_one_pass=one_pass)
        )
        out = tmp_path / str(one_pass)
        s = train(c, out, steps=1, progress=False, source=_source(c))
        log = json.loads((out / "train_log.jsonl").read_text().splitlines()[0])
        runs[one_pass] = (log, load_checkpoint(s.final_checkpoint).model_state)
    (la, wa), (lb, wb) = runs[True], runs[False]
    for k in ("loss", "data", "spatial"):
        assert la[k] == pytest.approx(lb[k], rel=1e-4, abs=1e-6)
    for name in wa:
        _torch.testing.assert_close(wa[name], wb[name], rtol=1e-4, atol=1e-6)
