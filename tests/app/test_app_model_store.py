"""Save as: atomic, never overwrites, never the loaded checkpoint; the loaded file is never written."""

from __future__ import annotations

import hashlib
import os

import pytest
from appfixtures import small_pipeline

from app.model_store import ModelOrigin, ModelStore, SaveRefused
from flowcore.train.checkpoint import load_checkpoint, save_checkpoint


@pytest.fixture
def loaded(tmp_path):
    p = small_pipeline()
    path = save_checkpoint(tmp_path / "loaded.pt", p.model, p.model_config)
    return (
        p,
        path,
        ModelStore(p.model, p.model_config, ModelOrigin(path, untrained=False), save_dir=tmp_path),
    )


def sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_save_as_writes_a_loadable_checkpoint_and_leaves_no_temp_file(loaded, tmp_path):
    p, _, store = loaded
    out = store.save_as(tmp_path / "new.pt", p.model, note="x")
    ck = load_checkpoint(out)
    assert ck.model_config == p.model_config and ck.extra["note"] == "x"
    assert sorted(os.listdir(tmp_path)) == ["loaded.pt", "new.pt"]


def test_save_as_refuses_to_overwrite_anything(loaded, tmp_path):
    p, _, store = loaded
    existing = tmp_path / "exists.pt"
    existing.write_bytes(b"precious")
    with pytest.raises(SaveRefused, match="already exists"):
        store.save_as(existing, p.model)
    assert existing.read_bytes() == b"precious"


def test_save_as_refuses_the_loaded_checkpoint_even_through_another_spelling(loaded, tmp_path):
    p, path, store = loaded
    before = sha(path)
    for spelling in (path, tmp_path / "." / "loaded.pt", tmp_path / "sub" / ".." / "loaded.pt"):
        with pytest.raises(SaveRefused):
            store.save_as(spelling, p.model)
    link = tmp_path / "alias.pt"
    link.symlink_to(path)
    with pytest.raises(SaveRefused):
        store.save_as(link, p.model)
    assert sha(path) == before


@pytest.mark.parametrize("bad", ["", "   ", "model.txt", "no/such/folder/x.pt", "a\x00b.pt"])
def test_save_as_refuses_bad_targets(loaded, bad):
    p, _, store = loaded
    with pytest.raises(SaveRefused):
        store.save_as(bad, p.model)


@pytest.mark.parametrize("outside", ["../escape.pt", "/tmp/escape.pt", "sub/../../escape.pt"])
def test_save_as_stays_inside_the_save_folder(loaded, tmp_path, outside):
    p, _, store = loaded
    (tmp_path / "sub").mkdir()
    with pytest.raises(SaveRefused, match="outside the save folder"):
        store.save_as(outside, p.model)
    assert not (tmp_path.parent / "escape.pt").exists()


def test_save_as_takes_names_relative_to_the_save_folder(loaded, tmp_path):
    p, _, store = loaded
    (tmp_path / "runs").mkdir()
    assert store.save_as("runs/a.pt", p.model) == tmp_path / "runs" / "a.pt"


def test_pristine_copy_is_independent_of_the_served_model(loaded):
    p, _, store = loaded
    ref = store.pristine_state_dict()
    for t in p.model.parameters():
        t.data.add_(1.0)  # what a finetune would do to a model in place
    fresh = store.fresh_model()
    for k, v in fresh.state_dict().items():
        assert (v == ref[k]).all()
