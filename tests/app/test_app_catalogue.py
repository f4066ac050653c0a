"""The catalogue: the only sequence ids a request can name, and the default twin 09."""

from __future__ import annotations

import pytest

from app.catalogue import Catalogue, UnknownSequence, discover_kitti_ids, normalise_seq_id


def test_ids_are_normalised_and_checked():
    assert (
        normalise_seq_id("9") == "09"
        and normalise_seq_id(9) == "09"
        and normalise_seq_id("0004") == "0004"
    )
    for bad in ("../09", "", "a/b", "x" * 33, "09\x00"):
        with pytest.raises(ValueError):
            normalise_seq_id(bad)


def test_kitti_roots_list_the_sequence_folders_by_name_only(tmp_path):
    for d in (
        "sequences/00",
        "sequences/09",
        "sequences/notes",
        "training/velodyne/0003",
        "training/velodyne/12",
    ):
        (tmp_path / d).mkdir(parents=True)
    assert discover_kitti_ids(tmp_path) == ["00", "0003", "09"]
    opened = []
    cat = Catalogue.for_serve(
        "09", tmp_path, opener=lambda seq, root: opened.append((seq, root)) or seq
    )
    assert cat.ids() == ["00", "0003", "09"] and all(
        cat.entry(s).source == "kitti" for s in cat.ids()
    )
    with pytest.raises(UnknownSequence):
        cat.open("05")
    assert opened == []
    assert cat.open("0003") == "0003" and cat.open("0003") == "0003"
    assert opened == [("0003", tmp_path)]  # opened once, lazily


def test_the_served_id_is_listed_even_where_the_root_lacks_it(tmp_path):
    cat = Catalogue.for_serve("07", tmp_path, opener=lambda seq, root: seq)
    assert cat.ids() == ["07"]  # opening it reports what is wrong with the root


def test_without_a_root_only_the_served_twin_is_listed():
    cat = Catalogue.for_serve("3", None, opener=lambda seq, root: seq)
    assert cat.ids() == ["03"] and cat.entry("03").source == "twin"


@pytest.mark.slow
def test_serves_twin_09_by_default(tmp_path):
    from fastapi.testclient import TestClient

    from app.bootstrap import build_state
    from app.config import ServeConfig
    from app.main import create_app

    state = build_state(ServeConfig(seq="09", save_dir=tmp_path))
    try:
        client = TestClient(create_app(state), base_url="http://127.0.0.1")
        detail = client.get("/api/sequences/09").json()
        assert detail["source"] == "twin" and detail["frames"] > 100
        r = client.get("/api/sequences/09/frames/1/result").json()
        assert (
            r["pair"] == [0, 1] and r["metrics"].get("epe_static_m") is not None
        )  # the twin has ground truth
        model = client.get("/api/model").json()
        assert model["untrained"] == (model["checkpoint_path"] is None)
    finally:
        state.close()
