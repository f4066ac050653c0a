"""The app on KITTI folders a user has, written here from the small street: an odometry
sequence without poses (frames, views and the trajectory answer; the reference is null
with a reason) and a raw drive (poses from oxts: the reference is there)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from appfixtures import StreetSequence, small_pipeline
from fastapi.testclient import TestClient

from app.bootstrap import build_services
from app.config import CacheLimits, ServeConfig
from app.main import create_app
from app.model_store import ModelOrigin
from flowcore.kitti.calib import OdometryCalib
from flowcore.kitti.formats import write_odometry_calib, write_times, write_velodyne_bin
from flowcore.kitti.raw import write_raw_drive_of

K = np.array([[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
CALIB = OdometryCalib(
    *(np.column_stack([K, [t, 0, 0]]) for t in (0, -386.1448, 45.38225, -337.2877)),
    T_cam0_from_lidar=np.array(
        [[0.0, -1, 0, -0.004], [0, 0, -1, -0.076], [1, 0, 0, -0.272], [0, 0, 0, 1]]
    ),
)
DRIVE = "2011_09_26_drive_0001_sync"
N = 4


def _street() -> StreetSequence:
    s = StreetSequence(N)
    s.calib = CALIB
    return s


def write_kitti(root: Path) -> Path:
    """Odometry 11 without poses and a raw drive, both of the street, under one root."""
    street = _street()
    d = root / "sequences" / "11"
    for i in range(N):
        write_velodyne_bin(d / "velodyne" / f"{i:06d}.bin", street.frame(i).points_lidar)
    write_odometry_calib(d / "calib.txt", CALIB)
    write_times(d / "times.txt", np.arange(N) * 0.1)
    write_raw_drive_of(street, root, DRIVE)
    return root


@pytest.fixture
def kitti_client(tmp_path) -> Iterator[TestClient]:
    root = write_kitti(tmp_path / "kitti")
    config = ServeConfig(
        seq="11",
        data_root=root,
        cache=CacheLimits(max_entries=16, max_mb=256.0),
        save_dir=tmp_path,
    )
    services = build_services(
        config,
        pipeline=small_pipeline(),
        origin=ModelOrigin(None, untrained=True),
        camera_network=None,
    )  # the default opener: the real KITTI readers
    try:
        app = create_app(services, viewer_port=None)
        with TestClient(app, base_url="http://127.0.0.1", raise_server_exceptions=False) as c:
            yield c
    finally:
        services.close()


def test_both_layouts_and_the_twins_are_listed(kitti_client):
    listed = {s["seq"]: s for s in kitti_client.get("/api/sequences").json()}
    assert listed["11"]["source"] == "kitti" and listed["11"]["current"]
    assert listed[DRIVE]["source"] == "kitti" and listed["twin-09"]["source"] == "twin"
    assert len(listed) == 2 + 22


def test_a_sequence_without_poses_serves_frames_views_and_a_trajectory(kitti_client):
    c = kitti_client
    assert c.get("/api/sequences/11").json()["frames"] == N
    r = c.get("/api/sequences/11/frames/2/result")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["pair"] == [1, 2] and body["reference_T_2_from_1"] is None
    assert "poses/11.txt: does not exist" in body["reference_note"]
    assert body["metrics"].get("epe_static_m") is None  # no flow ground truth
    for view in ("scene_flow", "motion_mask", "count"):
        png = c.get(f"/api/sequences/11/frames/2/views/{view}.png")
        assert png.status_code == 200 and png.content[:4] == b"\x89PNG", view
    assert c.get("/api/sequences/11/frames/3/boxes").status_code == 200
    t = c.get("/api/sequences/11/trajectory", params={"compute_to": N - 1, "wait": 30})
    assert t.status_code == 200, t.text
    t = t.json()
    assert t["reference"] is None and "poses/11.txt: does not exist" in t["reference_note"]
    assert t["estimated"]["frames"] == list(range(N)) and t["complete"]


def test_a_raw_drive_has_its_oxts_reference(kitti_client):
    c = kitti_client
    assert c.put("/api/current", json={"seq": DRIVE, "frame": 1}).status_code == 200
    body = c.get(f"/api/sequences/{DRIVE}/frames/1/result").json()
    assert body["reference_note"] is None
    ref = np.array(body["reference_T_2_from_1"])
    # the street's ego drives 1 m a frame along x: frame 0 is 1 m behind frame 1
    np.testing.assert_allclose(ref[:3, 3], [-1.0, 0.0, 0.0], atol=0.03)
    t = c.get(f"/api/sequences/{DRIVE}/trajectory", params={"compute_to": 2, "wait": 30}).json()
    assert t["reference_note"] is None and len(t["reference"]["frames"]) == N
    np.testing.assert_allclose(t["reference"]["positions"][3], [3.0, 0.0, 0.0], atol=0.05)
