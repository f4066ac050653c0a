"""The app on KITTI folders a user has, written here from the small street: an odometry
sequence without poses (frames, views and the trajectory answer; the reference is null
with a reason) and a raw drive (poses from oxts: the reference is there)."""

from __future__ import annotations

import time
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
    write_odometry_calib(root / "sequences" / "12" / "calib.txt", CALIB)  # and no scans
    return root


@pytest.fixture
def kitti_services(tmp_path):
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
    )
    yield services
    services.close()


def test_the_viewer_draws_kiss_icp_beside_the_estimate(kitti_services):
    import socket

    import viser

    from app.viewer.viewer import Viewer

    state = kitti_services.state
    job = state.trajectory_job("11", N - 1)
    deadline = time.monotonic() + 120
    while not state.work.get(job.id).finished and time.monotonic() < deadline:
        time.sleep(0.05)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    viewer = Viewer(kitti_services, server, start_thread=False)
    try:
        viewer.apply({"current", "scene"})
        nodes = server.scene._handle_from_node_name
        assert "/trajectory/kiss_icp" in nodes and nodes["/trajectory/kiss_icp"].visible
        assert not nodes["/trajectory/reference"].visible  # no poses
    finally:
        viewer.close()
        server.stop()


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
    assert len(listed) == 3 + 22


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
    # without poses the network's odometry comes beside KISS-ICP's, from the same job
    assert t["kiss_icp"]["frames"] == list(range(N)) and t["kiss_icp_note"] is None
    assert t["job"]["done"] == t["job"]["total"] == N - 1
    assert np.isfinite(np.array(t["kiss_icp"]["positions"])).all()
    # metrics that need ground truth are absent, and the result says why
    note = body["metrics_note"]
    assert "epe_static_m" in note and "no per-point flow ground truth" in note
    assert "poses/11.txt: does not exist" in note


def test_kiss_icp_is_only_beside_a_trajectory_without_poses(kitti_client):
    c = kitti_client
    t = c.get("/api/sequences/11/trajectory").json()
    assert t["kiss_icp"] is None and "not computed yet" in t["kiss_icp_note"]
    t = c.get(f"/api/sequences/{DRIVE}/trajectory", params={"compute_to": 2, "wait": 30}).json()
    assert t["reference"] is not None and t["kiss_icp"] is None and t["kiss_icp_note"] is None


def test_sequences_switch_without_a_restart(kitti_client):
    c = kitti_client
    listed = [s["seq"] for s in c.get("/api/sequences").json()]
    assert {"11", "12", DRIVE, "twin-09"} <= set(listed)
    for seq, frames in ((DRIVE, N), ("twin-09", None), ("11", N)):
        r = c.put("/api/current", json={"seq": seq})
        assert r.status_code == 200, r.text
        cur = r.json()
        assert (
            cur["seq"] == seq and cur["frame"] == 1 and (frames is None or cur["frames"] == frames)
        )
        assert c.get("/api/changes").json()["current"]["seq"] == seq
        current = {s["seq"]: s["current"] for s in c.get("/api/sequences").json()}
        assert current[seq] and sum(current.values()) == 1
        assert c.get(f"/api/sequences/{seq}/frames/1/result").status_code == 200
    # a listed folder without scans: refused with one readable line, the frame stays put
    r = c.put("/api/current", json={"seq": "12"})
    assert r.status_code == 422 and "velodyne" in r.json()["detail"], r.text
    assert c.get("/api/current").json()["seq"] == "11"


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


def test_real_scans_without_poses_get_kiss_icp_beside_the_network(shared_kitti, tmp_path):
    """The five real KITTI scans as odometry sequence 13 (no poses): the trajectory job
    registers them with KISS-ICP; the car moves ~0.1 m and turns ~0.4-0.5 deg a frame."""
    from flowcore.kitti.formats import read_velodyne_bin

    raw = sorted((shared_kitti / "raw_scans/velodyne_points/data").glob("*.bin"))
    d = tmp_path / "kitti" / "sequences" / "13"
    for i, src in enumerate(raw):
        write_velodyne_bin(d / "velodyne" / f"{i:06d}.bin", read_velodyne_bin(src))
    write_odometry_calib(d / "calib.txt", CALIB)
    config = ServeConfig(seq="13", data_root=tmp_path / "kitti", save_dir=tmp_path)
    services = build_services(
        config,
        pipeline=small_pipeline(),
        origin=ModelOrigin(None, untrained=True),
        camera_network=None,
    )
    try:
        c = TestClient(create_app(services), base_url="http://127.0.0.1")
        last = len(raw) - 1
        t = c.get("/api/sequences/13/trajectory", params={"compute_to": last, "wait": 30}).json()
        assert t["job"]["state"] == "done" and t["reference"] is None
        assert t["estimated"]["frames"] == t["kiss_icp"]["frames"] == list(range(len(raw)))
        xy = np.array(t["kiss_icp"]["positions"])[:, :2]
        steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        assert (0.03 < steps).all() and (steps < 0.3).all(), steps
        turned = abs(np.degrees(t["kiss_icp"]["yaw_rad"][-1]))
        assert 0.8 < turned < 3.0, turned  # ~0.45 deg a frame over 4 frames
    finally:
        services.close()
