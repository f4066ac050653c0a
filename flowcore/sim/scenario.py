"""A twin scenario: town, ego, agents, sensor; and rendering one frame of it.

Three ways to make one (:mod:`flowcore.sim.build`): procedural, along a KITTI poses file,
or replaying a KITTI tracking sequence. All frames are pure functions of the scenario and
the frame index, random draws included (seeded by seed, sequence and frame), so frames can
be rendered alone, in any order, in parallel, and come out byte-identical.

Frames: the map frame is internal (z up, road at the ego's start at z = 0 or below it by
the lidar height); ``T_world_from_map`` re-expresses everything in the output world,
KITTI's camera 0 of frame 0 (or, with ``--poses``, the world of the given poses).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowcore.conventions import FRAME_DT_S, invert_se3
from flowcore.frame import Boxes, FrameGT
from flowcore.kitti.calib import OdometryCalib
from flowcore.sim.agent_shapes import agent_mesh
from flowcore.sim.agents import AgentTable, Poses, T_map_from_box, box_corners
from flowcore.sim.fastmath import apply, rotate
from flowcore.sim.lidar import (
    LidarConfig,
    beam_elevations_deg,
    cast_limit,
    ray_directions32,
    returns,
)
from flowcore.sim.meshes import TriMesh
from flowcore.sim.raycast import RayScene
from flowcore.sim.truth import ground_truth
from flowcore.sim.world import World

AGENT_REACH_M = 125.0
LABEL_RANGE_M = 80.0  # agents within this horizontal distance are labelled (KITTI labels ~80 m)
# Scenario.boxes computes the labels of this many consecutive frames at once and keeps them.
# The agents' motion laws are vectorised over time: on twins 09 / 08 one frame alone takes
# 8.5 / 9.3 ms, a block of 16 frames 14 / 20 ms. A pair (two frames, mostly in one block)
# costs what it did, and the frames after it (Next, playback, eval) about 1 ms each.
BOX_BLOCK_FRAMES = 16


@dataclass(frozen=True)
class Scenario:
    """Everything a twin frame is made of.

    Attributes:
        name: two-digit twin id.
        seed: random seed.
        T_map_from_lidar: (T, 4, 4) ego lidar poses in the map frame.
        T_world_from_map: (4, 4) map into the output world.
        T_world_from_lidar: (T, 4, 4) ego lidar poses in the output world; for a poses file
            exactly ``pose @ Tr`` (not the round trip through the map frame).
        calib: camera calibration (Tr = T_cam0_from_lidar).
        world: static geometry.
        agents: moving agents.
        lidar: the sensor.
        source: how it was made ("procedural", "poses:PATH", "replay:ROOT:SEQ").
    """

    name: str
    seed: int
    T_map_from_lidar: np.ndarray
    T_world_from_map: np.ndarray
    T_world_from_lidar: np.ndarray
    calib: OdometryCalib
    world: World
    agents: AgentTable
    lidar: LidarConfig
    source: str
    # block index -> (first box of each frame of the block and one past the last, (F + 1,);
    # the block's boxes); filled by :meth:`boxes`, never part of equality
    _box_blocks: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.T_map_from_lidar)

    def time_s(self, index: int) -> float:
        return index * FRAME_DT_S

    def agent_poses(self, index: int) -> Poses:
        return self.agents.poses(self.time_s(index))

    def boxes(self, index: int, poses: Poses | None = None) -> Boxes:
        """Boxes in the lidar frame of frame ``index``: agents alive and within ``LABEL_RANGE_M``.

        Args:
            poses: the agents' poses at that frame, when already computed.
        """
        if poses is not None:
            one = Poses(poses.centre[None], poses.yaw[None], poses.alive[None])
            return self.boxes_of_frames(np.array([index]), one)[1]
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} is outside the scenario's {len(self)} frames")
        block = index // BOX_BLOCK_FRAMES
        got = self._box_blocks.get(block)
        if got is None:  # two threads may both compute it: the same boxes, either is kept
            got = self._box_block(block)
            self._box_blocks[block] = got
        starts, boxes = got
        k = index - block * BOX_BLOCK_FRAMES
        rows = slice(int(starts[k]), int(starts[k + 1]))
        return Boxes(
            centre_lidar=boxes.centre_lidar[rows].copy(),
            size_lwh=boxes.size_lwh[rows].copy(),
            yaw_rad=boxes.yaw_rad[rows].copy(),
            track_id=boxes.track_id[rows].copy(),
            cls=boxes.cls[rows].copy(),
        )

    def _box_block(self, block: int) -> tuple[np.ndarray, Boxes]:
        """The boxes of frames ``block * BOX_BLOCK_FRAMES`` onwards (at most that many), in one
        vectorised evaluation of the agents: (F + 1,) offsets of each frame's first box, and
        the boxes, frame by frame."""
        frames = np.arange(block * BOX_BLOCK_FRAMES, min((block + 1) * BOX_BLOCK_FRAMES, len(self)))
        poses = self.agents.poses(frames * FRAME_DT_S)
        frame_of_box, boxes = self.boxes_of_frames(frames, poses)
        starts = np.searchsorted(frame_of_box, np.append(frames, frames[-1] + 1))
        return starts, boxes

    def boxes_of_frames(self, frames: np.ndarray, poses: Poses) -> tuple[np.ndarray, Boxes]:
        """Boxes of several frames at once: ``poses`` (F, A, ...) at ``frames`` (F,).

        Returns:
            (K,) frame of each box, and the K boxes, each in its own frame's lidar frame.
        """
        T_map_from_lidar = self.T_map_from_lidar[frames]
        ego_xy = T_map_from_lidar[:, None, :2, 3]
        near = np.hypot(*np.moveaxis(poses.centre[..., :2] - ego_xy, -1, 0)) < LABEL_RANGE_M
        f, k = np.nonzero(poses.alive & near)
        T_lidar_from_map = invert_se3(T_map_from_lidar)[f]
        R, t = T_lidar_from_map[:, :3, :3], T_lidar_from_map[:, :3, 3]
        centre = np.einsum("kij,kj->ki", R, poses.centre[f, k]) + t
        yaw = poses.yaw[f, k]
        heading = np.einsum(
            "kij,kj->ki", R, np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(len(k))])
        )
        boxes = Boxes(
            centre_lidar=centre,
            size_lwh=self.agents.size_lwh[k].copy(),
            yaw_rad=np.arctan2(heading[:, 1], heading[:, 0]),
            track_id=self.agents.track_id[k].copy(),
            cls=self.agents.cls[k].copy(),
        )
        return np.asarray(frames)[f], boxes

    def render(self, index: int, *, last_index: int | None = None) -> tuple[np.ndarray, FrameGT]:
        """Scan and ground truth of frame ``index``.

        Args:
            last_index: the sequence's last frame (default ``len - 1``); its next-frame ground
                truth is NaN because the next pose is not part of the sequence.

        Returns:
            points (N, 4) float32 in the lidar frame, and per-point ground truth.
        """
        last = len(self) - 1 if last_index is None else last_index
        rng = np.random.default_rng([self.seed, int(self.name), index, 0x5CA9])
        cfg = self.lidar
        T = self.T_map_from_lidar[index]
        origin = T[:3, 3]
        dirs_lidar = ray_directions32(cfg)
        dirs = rotate(T[:3, :3], dirs_lidar)  # float32, as Embree casts
        limit = cast_limit(cfg)
        static_scene = self.world.scene_near(origin)
        face, rng_m, normal = static_scene.cast(origin, dirs, limit)
        material = np.where(face >= 0, static_scene.material[np.maximum(face, 0)], -1).astype(
            np.int64
        )
        agent = np.full(len(dirs), -1, dtype=np.int64)
        t = self.time_s(index)
        poses = self.agents.poses(t)
        self._cast_agents(poses, T, dirs, rng_m, material, agent, normal)
        hit = (material >= 0) & (rng_m < limit)
        idx = np.flatnonzero(hit)
        d = dirs[idx]
        n = normal[idx]
        # |cos| of the incidence angle; Embree's normals are not unit length
        cos = np.abs(n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2])
        cos /= np.maximum(np.sqrt(n[:, 0] ** 2 + n[:, 1] ** 2 + n[:, 2] ** 2), 1e-12)
        r_exact = rng_m[idx].astype(np.float64)
        keep, r_noisy, intensity = returns(
            material[idx], cos, r_exact, origin + d * r_exact[:, None], rng, cfg
        )
        idx, r_noisy, intensity = idx[keep], r_noisy[keep], intensity[keep]
        points = np.empty((len(idx), 4), dtype=np.float32)
        points[:, :3] = dirs_lidar[idx] * r_noisy[:, None].astype(np.float32)
        points[:, 3] = intensity
        return points, ground_truth(self, index, last, points, agent[idx], t, poses)

    def _cast_agents(
        self, poses: Poses, T: np.ndarray, dirs: np.ndarray, rng_m, material, agent, normal
    ) -> None:
        """Cast the rays that can reach an agent against the agents posed now, in place."""
        origin = T[:3, 3]
        near = np.flatnonzero(
            poses.alive & (np.hypot(*(poses.centre[:, :2] - origin[:2]).T) < AGENT_REACH_M)
        )
        if not len(near):
            return
        Tb = T_map_from_box(poses.centre[near], poses.yaw[near])
        parts, owner = [], []
        for j, a in enumerate(near):
            m = agent_mesh(
                str(self.agents.cls[a]),
                *map(float, self.agents.size_lwh[a]),
                str(self.agents.paint[a]),
            )
            parts.append(m.transformed(Tb[j]))
            owner.append(np.full(len(m.faces), a))
        mesh = TriMesh.concat(parts)
        owner = np.concatenate(owner)
        rays = self._rays_towards(
            poses.centre[near], poses.yaw[near], self.agents.size_lwh[near], T
        )
        if not len(rays):
            return
        scene = RayScene(mesh, origin)
        f, r, nrm = scene.cast(origin, dirs[rays], rng_m[rays])
        got = f >= 0
        sel = rays[got]
        rng_m[sel] = r[got]
        material[sel] = mesh.material[f[got]]
        agent[sel] = owner[f[got]]
        normal[sel] = nrm[got]

    def _rays_towards(
        self, centre: np.ndarray, yaw: np.ndarray, size: np.ndarray, T: np.ndarray
    ) -> np.ndarray:
        """Indices of the rays within the azimuth and elevation span of some agent's box."""
        cfg = self.lidar
        corners = box_corners(centre, yaw, size)  # (K, 8, 3) map
        local = apply(invert_se3(T), corners.reshape(-1, 3)).reshape(-1, 8, 3)
        rxy = np.hypot(local[..., 0], local[..., 1])
        el = np.arctan2(local[..., 2], rxy)
        # azimuths relative to the box centre's, so a box straddling +-pi has no wrap
        az_c = np.arctan2(local[..., 1].mean(axis=1), local[..., 0].mean(axis=1))
        rel = (np.arctan2(local[..., 1], local[..., 0]) - az_c[:, None] + np.pi) % (
            2 * np.pi
        ) - np.pi
        step = 2 * np.pi / cfg.azimuth_steps
        ring_el = np.radians(beam_elevations_deg(cfg))
        mask = np.zeros((len(ring_el), cfg.azimuth_steps), dtype=bool)
        for k in range(len(centre)):
            if rxy[k].min() < 1e-3 or np.ptp(rel[k]) > np.pi:  # the sensor is beside or inside it
                mask[:, :] = True
                break
            rows = (ring_el >= el[k].min() - 0.01) & (ring_el <= el[k].max() + 0.01)
            lo = int(np.floor((az_c[k] + rel[k].min() + np.pi) / step)) - 1
            hi = int(np.ceil((az_c[k] + rel[k].max() + np.pi) / step)) + 1
            mask[np.ix_(rows, np.arange(lo, hi + 1) % cfg.azimuth_steps)] = True
        return np.flatnonzero(mask.ravel())
