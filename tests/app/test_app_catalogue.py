"""The catalogue: the only sequence ids a request can name, and the default twin 09."""

from __future__ import annotations

import pytest

from app.catalogue import Catalogue, UnknownSequence, discover_kitti_ids, normalise_seq_id

TWINS = [f"twin-{i:02d}" for i in range(22)]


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
    kitti = ["00", "0003", "09"]
    assert cat.ids() == kitti + TWINS and all(cat.entry(s).source == "kitti" for s in kitti)
    with pytest.raises(UnknownSequence):
        cat.open("05")
    assert opened == []
    assert cat.open("0003") == "0003" and cat.open("0003") == "0003"
    assert opened == [("0003", tmp_path)]  # opened once, lazily
    # the twins beside a KITTI root: opened as the twin (no root), listed as twin-NN
    assert cat.entry("twin-21").source == "twin" and cat.open("twin-21") == "21"
    assert opened[-1] == ("21", None)


def test_raw_drives_are_listed_by_folder_name(tmp_path):
    for d in (
        "2011_09_26/2011_09_26_drive_0001_sync/velodyne_points",
        "2011_09_26/2011_09_26_drive_0005_sync/velodyne_points",
        "2011_09_26/2011_09_26_drive_0009_extract/velodyne_points",  # not a synced drive
        "2011_09_26/2011_09_30_drive_0002_sync/velodyne_points",  # another date's name
        "2011_09_26/2011_09_26_drive_0007_sync/oxts",  # no scans folder
        "notes/2011_09_26_drive_0003_sync/velodyne_points",  # not a DATE folder
    ):
        (tmp_path / d).mkdir(parents=True)
    drives = ["2011_09_26_drive_0001_sync", "2011_09_26_drive_0005_sync"]
    assert discover_kitti_ids(tmp_path) == drives
    assert discover_kitti_ids(tmp_path / "2011_09_26") == drives  # the DATE folder itself
    cat = Catalogue.for_serve(drives[1], tmp_path, opener=lambda seq, root: (seq, root))
    assert cat.ids()[:2] == drives and cat.open(drives[1]) == (drives[1], tmp_path)


def test_the_served_id_is_listed_even_where_the_root_lacks_it(tmp_path):
    cat = Catalogue.for_serve("07", tmp_path, opener=lambda seq, root: seq)
    assert cat.ids() == ["07", *TWINS]  # opening it reports what is wrong with the root


def test_without_a_root_every_twin_is_listed():
    cat = Catalogue.for_serve("3", None, opener=lambda seq, root: (seq, root))
    assert cat.ids() == [f"{i:02d}" for i in range(22)]
    assert all(cat.entry(s).source == "twin" for s in cat.ids())
    assert cat.open("03") == ("03", None) and cat.open("17") == ("17", None)


@pytest.mark.slow
def test_serves_twin_09_by_default(tmp_path):
    from fastapi.testclient import TestClient

    from app.bootstrap import build_services
    from app.config import ServeConfig
    from app.main import create_app

    services = build_services(ServeConfig(seq="09", save_dir=tmp_path))
    try:
        client = TestClient(create_app(services), base_url="http://127.0.0.1")
        detail = client.get("/api/sequences/09").json()
        assert detail["source"] == "twin" and detail["frames"] > 100
        r = client.get("/api/sequences/09/frames/1/result").json()
        assert (
            r["pair"] == [0, 1] and r["metrics"].get("epe_static_m") is not None
        )  # the twin has ground truth
        model = client.get("/api/model").json()
        assert model["untrained"] == (model["checkpoint_path"] is None)
    finally:
        services.close()
