"""Twins driven by a recording: along a KITTI poses file, or replaying KITTI tracking.

The town is laid along the recorded path (the path is the right lane of the main road;
side streets where the path runs straight). With a poses file the ego keeps its poses
exactly, ``T_world_from_lidar = pose @ Tr``, and procedural traffic fills the road; a
tracking replay takes its ego from GPS/IMU and its agents from the label tracks, with
their recorded boxes, moving between labelled frames by interpolation, and nothing of the
town may overlap where a track has been.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowcore.conventions import LIDAR_HEIGHT_M, invert_se3
from flowcore.errors import FlowvizError
from flowcore.sim.agents import AgentTable
from flowcore.sim.build import (
    PART_LAYOUT,
    PART_STREETS,
    PART_STYLE,
    PART_TRAFFIC,
    component_rng,
    parse_seq_id,
)
from flowcore.sim.ego import EgoTrack, recorded_ego
from flowcore.sim.layout import lay_out
from flowcore.sim.lidar import LidarConfig
from flowcore.sim.placed import footprint
from flowcore.sim.plan import TownPlan, place_side_streets
from flowcore.sim.rig import TWIN_CALIB
from flowcore.sim.route import from_path
from flowcore.sim.scenario import Scenario
from flowcore.sim.style import style_for
from flowcore.sim.tracks import ReplayGroup
from flowcore.sim.traffic import make_traffic
from flowcore.sim.world import World


def _along_path(
    name: str, num: int, seed: int, T_map_from_lidar: np.ndarray, *, reserved: list[np.ndarray] = ()
) -> tuple[TownPlan, World, EgoTrack]:
    """Town along a recorded path (roads, side streets, objects) and the ego on it."""
    style = style_for(num, component_rng(seed, num, PART_STYLE))
    path = T_map_from_lidar[:, :3, 3] - np.array([0.0, 0.0, LIDAR_HEIGHT_M])
    try:
        main, foot = from_path(path, lateral_m=-style.road.lane_centre_m)
    except ValueError as exc:
        raise FlowvizError(f"cannot lay a town along these poses: {exc}") from None
    streets = place_side_streets(
        component_rng(seed, num, PART_STREETS), style, main, (30.0, main.length_m - 30.0)
    )
    plan = TownPlan(style, main, streets, np.zeros((0, 2)))
    world = World(plan, lay_out(plan, component_rng(seed, num, PART_LAYOUT), reserved=reserved))
    return plan, world, recorded_ego(T_map_from_lidar, foot)


def from_poses(
    seq_id: str | int, poses_path: str | Path, seed: int = 0, *, lidar: LidarConfig = LidarConfig()
) -> Scenario:
    """Twin whose ego follows a KITTI poses file: T_world_from_lidar = pose @ Tr exactly."""
    from flowcore.kitti.poses import read_poses

    name, num = parse_seq_id(seq_id)
    p = Path(poses_path)
    if not p.is_file():
        raise FlowvizError(f"{p}: poses file does not exist")
    T_world_from_cam0 = read_poses(p)
    if len(T_world_from_cam0) < 2:
        raise FlowvizError(f"{p}: needs at least 2 poses, has {len(T_world_from_cam0)}")
    T_world_from_lidar = T_world_from_cam0 @ TWIN_CALIB.T_cam0_from_lidar
    # map: the first lidar frame, lowered so the road under it is z = 0
    lower = np.eye(4)
    lower[2, 3] = LIDAR_HEIGHT_M
    T_map_from_world = lower @ invert_se3(T_world_from_lidar[0])
    T_map_from_lidar = T_map_from_world @ T_world_from_lidar
    plan, world, ego = _along_path(name, num, seed, T_map_from_lidar)
    agents = make_traffic(
        plan,
        ego.profile,
        (len(T_map_from_lidar) - 1) * 0.1 + 1.0,
        component_rng(seed, num, PART_TRAFFIC),
    )
    return Scenario(
        name,
        int(seed),
        T_map_from_lidar,
        invert_se3(T_map_from_world),
        T_world_from_lidar,
        TWIN_CALIB,
        world,
        agents,
        lidar,
        f"poses:{p}",
    )


def from_tracking(
    seq_id: str | int,
    root: str | Path,
    tracking_seq: str,
    seed: int = 0,
    *,
    lidar: LidarConfig = LidarConfig(),
) -> Scenario:
    """Twin replaying a KITTI tracking sequence: its ego (GPS/IMU) and its labelled tracks."""
    from flowcore.kitti.tracking import KittiTrackingSequence

    name, num = parse_seq_id(seq_id)
    seq = KittiTrackingSequence(root, tracking_seq)
    T_world_from_lidar = seq.poses()  # world = lidar of frame 0
    lower = np.eye(4)
    lower[2, 3] = LIDAR_HEIGHT_M
    T_map_from_lidar = lower @ T_world_from_lidar
    tracks = _tracks(seq, T_map_from_lidar)
    reserved = [fp for tr in tracks.values() for fp in tr["footprints"]]
    plan, world, _ = _along_path(name, num, seed, T_map_from_lidar, reserved=reserved)
    agents = _replay_agents(tracks, world)
    # output world: camera 0 of frame 0 (KITTI odometry's convention)
    T_world_from_map = TWIN_CALIB.T_cam0_from_lidar @ invert_se3(T_map_from_lidar[0])
    src = f"replay:{Path(root)}:{seq.name}"
    T_world_from_lidar = T_world_from_map @ T_map_from_lidar
    return Scenario(
        name,
        int(seed),
        T_map_from_lidar,
        T_world_from_map,
        T_world_from_lidar,
        TWIN_CALIB,
        world,
        agents,
        lidar,
        src,
    )


def _tracks(seq, T_map_from_lidar: np.ndarray) -> dict[int, dict]:
    """Labelled boxes of every track, in the map frame, by track id."""
    out: dict[int, dict] = {}
    for i in range(len(seq)):
        b = seq.boxes(i)
        T = T_map_from_lidar[i]
        centre = b.centre_lidar @ T[:3, :3].T + T[:3, 3]
        head = (
            np.column_stack([np.cos(b.yaw_rad), np.sin(b.yaw_rad), np.zeros(len(b))]) @ T[:3, :3].T
        )
        yaw = np.arctan2(head[:, 1], head[:, 0])
        for k in range(len(b)):
            tid = int(b.track_id[k])
            if tid < 0:
                continue
            tr = out.setdefault(
                tid,
                {
                    "frames": [],
                    "centre": [],
                    "yaw": [],
                    "size": [],
                    "cls": str(b.cls[k]),
                    "footprints": [],
                },
            )
            tr["frames"].append(i)
            tr["centre"].append(centre[k])
            tr["yaw"].append(yaw[k])
            tr["size"].append(b.size_lwh[k])
            tr["footprints"].append(
                footprint(
                    centre[k, :2], float(yaw[k]), b.size_lwh[k, 0] + 0.5, b.size_lwh[k, 1] + 0.5
                )
            )
    return out


def _replay_agents(tracks: dict[int, dict], world: World) -> AgentTable:
    ids = sorted(tracks)
    size = np.array([np.median(np.array(tracks[t]["size"]), axis=0) for t in ids]).reshape(-1, 3)
    centres = []
    for t, sz in zip(ids, size, strict=True):
        c = np.array(tracks[t]["centre"])
        # stand on the twin's road: labelled heights and the road model differ by centimetres
        c[:, 2] = world.ground_z(c[:, :2]) + sz[2] / 2
        centres.append(c)
    group = ReplayGroup(
        np.arange(len(ids)),
        size[:, 2],
        [tracks[t]["frames"] for t in ids],
        centres,
        [tracks[t]["yaw"] for t in ids],
        0.1,
    )
    return AgentTable(
        track_id=np.array(ids, dtype=np.int64),
        cls=np.array([tracks[t]["cls"] for t in ids], dtype=object),
        size_lwh=size,
        paint=np.array(
            [("car_paint_light", "car_paint_dark", "car_paint_red")[t % 3] for t in ids],
            dtype=object,
        ),
        groups=(group,) if ids else (),
    )
