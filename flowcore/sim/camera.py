"""The twin's left colour camera (KITTI ``image_2``): ray-cast images and per-pixel truth.

The camera is KITTI's camera 2 as the twin's ``calib.txt`` describes it: the intrinsics of
``P2`` and ``T_cam2_from_lidar = T_cam_from_rectcam0(P2) @ Tr``, at the ego pose of the
frame. An image of scale ``s`` has ``round(1241 s) x round(376 s)`` pixels and the
projections ``S @ P`` with ``S = [[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1]]`` (a
pixel centre (u, v) of the full image lies at ``s (u + 0.5) - 0.5`` in the scaled one); the
twin writes those to the ``calib.txt`` of a sequence with images of that scale.

Rendering casts one ray per pixel, through the pixel centre, into the same Embree scenes
the lidar casts into (the static tiles near the ego, and the agents posed at the frame
time). Colour = procedural texture (:mod:`flowcore.sim.texture`, fixed to the world or to
the agent's box) x (ambient + Lambert under a fixed sun), blended towards the horizon
colour with distance (aerial haze); rays that hit nothing within ``max_range_m`` see a sky
that depends on their direction only. No noise: a frame is a pure function of the
scenario, the frame index and the config, bit-identical whenever it is rendered.

Ground truth (:class:`~flowcore.frame.CameraGT`): depth along the optical axis (inf for
sky), optical flow to the next frame from the lidar ground truth's next-position rule
(:mod:`flowcore.sim.truth`: static points move with the ego, ``T_next_from_this`` from the
output poses; an agent's point rides its box to the box's next pose), the visibility of
each point in the next image (a ray from the next camera to the point's next position
must arrive unobstructed), the moving mask and instance ids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from flowcore.conventions import invert_se3
from flowcore.frame import CameraGT
from flowcore.kitti.calib import OdometryCalib
from flowcore.sim import texture
from flowcore.sim.agent_shapes import agent_mesh
from flowcore.sim.agents import Poses, T_map_from_box
from flowcore.sim.fastmath import apply, rotate
from flowcore.sim.meshes import TriMesh
from flowcore.sim.raycast import RayScene
from flowcore.sim.rig import IMAGE_SIZE_WH
from flowcore.sim.truth import VELOCITY_STEP_S

if TYPE_CHECKING:
    from flowcore.sim.scenario import Scenario

DEFAULT_CAMERA_SCALE = 0.5  # 621 x 188 px: ~0.2 s a frame on one core (docs/camera.md)
MOVING_SPEED_MPS = 0.3  # as flowcore.grid.gt.GTConfig: 3 cm per frame
AGENT_MARGIN_M = 4.0  # agents whose centre is this much beyond the farthest ray end are skipped
_SKY_ZENITH = (95.0, 140.0, 205.0)
_SKY_HORIZON = (200.0, 212.0, 224.0)


@dataclass(frozen=True)
class CameraConfig:
    """How the twin's camera renders.

    Attributes:
        scale: image scale against KITTI's 1241 x 376 (0 < scale <= 1).
        max_range_m: farthest surface drawn; beyond it is sky. The static scenes hold the
            tiles within 150 m of the lidar, so farther would depend on the tile set.
        sun_elevation_deg, sun_azimuth_deg: the fixed sun, in the twin's map frame.
        ambient: sky light on a surface facing up (0.8 of it on a wall, 0.6 facing down).
        sun: direct light on a surface facing the sun.
        haze_m: distance over which colours fade towards the horizon colour (1 - 1/e).
    """

    scale: float = DEFAULT_CAMERA_SCALE
    max_range_m: float = 145.0
    sun_elevation_deg: float = 40.0
    sun_azimuth_deg: float = 35.0
    ambient: float = 0.45
    sun: float = 0.65
    haze_m: float = 300.0

    def __post_init__(self) -> None:
        s = self.scale
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s):
            raise ValueError(f"camera scale must be a number in (0, 1], got {s!r}")
        if not 0.0 < float(s) <= 1.0:
            raise ValueError(f"camera scale must be in (0, 1], got {s}")
        if image_size(float(s))[1] < 8:
            raise ValueError(f"camera scale {s} gives images under 8 px high")
        object.__setattr__(self, "scale", float(s))

    @property
    def size_wh(self) -> tuple[int, int]:
        return image_size(self.scale)

    def key(self) -> dict:
        """What a cached image depends on besides the generator (for markers, manifests)."""
        return {
            "scale": self.scale,
            "max_range_m": self.max_range_m,
            "sun_deg": [self.sun_elevation_deg, self.sun_azimuth_deg],
            "light": [self.ambient, self.sun, self.haze_m],
        }

    @property
    def sun_map(self) -> np.ndarray:
        e, a = math.radians(self.sun_elevation_deg), math.radians(self.sun_azimuth_deg)
        return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def image_size(scale: float) -> tuple[int, int]:
    """(width, height) px of images of ``scale``: KITTI's 1241 x 376 scaled, rounded half up."""
    w, h = IMAGE_SIZE_WH
    return int(math.floor(w * scale + 0.5)), int(math.floor(h * scale + 0.5))


def scale_matrix(scale: float) -> np.ndarray:
    """(3, 3) pixel map of a rescale with pixel centres kept: u' + 0.5 = s (u + 0.5)."""
    s = float(scale)
    return np.array([[s, 0.0, 0.5 * (s - 1.0)], [0.0, s, 0.5 * (s - 1.0)], [0.0, 0.0, 1.0]])


def scaled_calib(calib: OdometryCalib, scale: float) -> OdometryCalib:
    """The calibration of images of ``scale``: every ``P`` left-multiplied by
    :func:`scale_matrix`; ``Tr`` unchanged (camera positions do not move)."""
    if float(scale) == 1.0:
        return calib
    S = scale_matrix(scale)
    return OdometryCalib(
        P0=S @ calib.P0,
        P1=S @ calib.P1,
        P2=S @ calib.P2,
        P3=S @ calib.P3,
        T_cam0_from_lidar=calib.T_cam0_from_lidar.copy(),
    )


@lru_cache(maxsize=8)
def _pixel_rays(K: tuple[float, ...], w: int, h: int) -> np.ndarray:
    """(H * W, 3) float64 unit directions in the camera frame through the pixel centres."""
    Kinv = np.linalg.inv(np.array(K).reshape(3, 3))
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    d = rotate(Kinv, pix)
    d /= np.sqrt((d * d).sum(axis=1))[:, None]
    d.setflags(write=False)
    return d


def camera_pose(scenario: Scenario, index: int, config: CameraConfig) -> np.ndarray:
    """(4, 4) T_map_from_cam2 of frame ``index`` (camera 2 frame: x right, y down, z ahead)."""
    calib = scaled_calib(scenario.calib, config.scale)
    return scenario.T_map_from_lidar[index] @ invert_se3(calib.T_cam2_from_lidar)


@dataclass
class _Hits:
    """First hits of rays from one origin: static world and agents together."""

    range_m: np.ndarray  # (N,) float32, max range where nothing was hit
    material: np.ndarray  # (N,) int64, -1 where nothing was hit
    agent: np.ndarray  # (N,) int64 agent table position, -1 for the static world
    normal: np.ndarray  # (N, 3) float32 unnormalised
    T_map_from_box: dict[int, np.ndarray]  # agent -> its box pose now


def cast_world(
    scenario: Scenario,
    index: int,
    time_s: float,
    origin_map: np.ndarray,
    dirs_map: np.ndarray,
    max_range: np.ndarray,
) -> _Hits:
    """Cast rays from ``origin_map`` against frame ``index``'s static scene and the agents
    posed at ``time_s``."""
    T = scenario.T_map_from_lidar[index]
    scene = scenario.world.scene_near(T[:3, 3])
    face, rng_m, normal = scene.cast(origin_map, dirs_map, max_range)
    material = np.where(face >= 0, scene.material[np.maximum(face, 0)], -1).astype(np.int64)
    agent = np.full(len(dirs_map), -1, dtype=np.int64)
    boxes: dict[int, np.ndarray] = {}
    poses = scenario.agents.poses(time_s)
    reach = float(max_range.max(initial=0.0)) + AGENT_MARGIN_M
    near = np.flatnonzero(
        poses.alive & (np.hypot(*(poses.centre[:, :2] - origin_map[:2]).T) < reach)
    )
    if len(near):
        Tb = T_map_from_box(poses.centre[near], poses.yaw[near])
        parts, owner = [], []
        for j, a in enumerate(near):
            m = agent_mesh(
                str(scenario.agents.cls[a]),
                *map(float, scenario.agents.size_lwh[a]),
                str(scenario.agents.paint[a]),
            )
            parts.append(m.transformed(Tb[j]))
            owner.append(np.full(len(m.faces), a))
            boxes[int(a)] = Tb[j]
        mesh = TriMesh.concat(parts)
        owner = np.concatenate(owner)
        rays = _rays_near_boxes(poses, near, scenario.agents.size_lwh, origin_map, dirs_map)
        if len(rays):
            f, r, nrm = RayScene(mesh, origin_map).cast(origin_map, dirs_map[rays], rng_m[rays])
            got = f >= 0
            sel = rays[got]
            rng_m[sel] = r[got]
            material[sel] = mesh.material[f[got]]
            agent[sel] = owner[f[got]]
            normal[sel] = nrm[got]
    return _Hits(rng_m, material, agent, normal, boxes)


def _rays_near_boxes(
    poses: Poses, near: np.ndarray, size_lwh: np.ndarray, origin: np.ndarray, dirs: np.ndarray
) -> np.ndarray:
    """Indices of the rays that pass within an agent's bounding sphere (a cheap pre-filter).

    Agents outside the cone holding every ray (the camera's field of view) are skipped.
    """
    centre = poses.centre[near] - origin  # (K, 3)
    radius = 0.5 * np.sqrt((size_lwh[near] ** 2).sum(axis=1)) + 0.05
    dist = np.sqrt((centre * centre).sum(axis=1))
    axis = dirs.mean(axis=0, dtype=np.float64)
    axis /= max(float(np.linalg.norm(axis)), 1e-12)
    a32 = axis.astype(np.float32)
    cos_min = (dirs[:, 0] * a32[0] + dirs[:, 1] * a32[1] + dirs[:, 2] * a32[2]).min()
    cone = math.acos(float(np.clip(cos_min, -1.0, 1.0)))
    keep = np.zeros(len(dirs), dtype=bool)
    for c, rad, dc in zip(centre, radius, dist, strict=True):
        if dc <= rad:  # the camera inside the sphere: every ray
            return np.arange(len(dirs))
        off = math.acos(float(np.clip(c @ axis / dc, -1.0, 1.0)))
        if off - math.asin(rad / dc) > cone:
            continue
        c32 = c.astype(np.float32)
        along = dirs[:, 0] * c32[0] + dirs[:, 1] * c32[1] + dirs[:, 2] * c32[2]
        keep |= (along > 0) & (np.float32(dc * dc) - along * along < np.float32(rad * rad))
    return np.flatnonzero(keep)


def _sky(dirs_map: np.ndarray) -> np.ndarray:
    """(N, 3) float32 sky colour of map-frame directions (elevation gradient)."""
    t = np.clip(dirs_map[:, 2].astype(np.float32) / 0.45, 0.0, 1.0) ** 0.8
    h, z = np.asarray(_SKY_HORIZON, np.float32), np.asarray(_SKY_ZENITH, np.float32)
    return h + (z - h) * t[:, None]


def render_camera(
    scenario: Scenario,
    index: int,
    config: CameraConfig = CameraConfig(),
    *,
    last_index: int | None = None,
    with_truth: bool = True,
) -> tuple[np.ndarray, CameraGT | None]:
    """Image and per-pixel ground truth of frame ``index``.

    Args:
        last_index: the sequence's last frame (default ``len - 1``): its flow is NaN and
            nothing of it is visible in a next frame that is not part of the sequence.
        with_truth: False returns ``(image, None)`` and skips the next-frame casting.

    Returns:
        (H, W, 3) uint8 RGB, and :class:`~flowcore.frame.CameraGT`.
    """
    last = len(scenario) - 1 if last_index is None else last_index
    calib = scaled_calib(scenario.calib, config.scale)
    K = calib.P2[:, :3]
    w, h = config.size_wh
    dirs_cam = _pixel_rays(tuple(K.ravel()), w, h)
    T_lidar_from_cam = invert_se3(calib.T_cam2_from_lidar)
    T_map_from_lidar = scenario.T_map_from_lidar[index]
    T_map_from_cam = T_map_from_lidar @ T_lidar_from_cam
    origin = T_map_from_cam[:3, 3]
    dirs64 = rotate(T_map_from_cam[:3, :3], dirs_cam)
    dirs = dirs64.astype(np.float32)
    n_pix = len(dirs)
    limit = np.full(n_pix, config.max_range_m, dtype=np.float32)
    t = scenario.time_s(index)
    hits = cast_world(scenario, index, t, origin, dirs, limit)
    hit = np.flatnonzero((hits.material >= 0) & (hits.range_m < config.max_range_m))
    r = hits.range_m[hit].astype(np.float64)
    d = dirs64[hit]
    p_map = origin + d * r[:, None]
    n = hits.normal[hit].astype(np.float64)
    n /= np.maximum(np.sqrt((n * n).sum(axis=1)), 1e-12)[:, None]
    cos = (n * d).sum(axis=1)
    n[cos > 0] *= -1.0  # face the camera
    cos = np.abs(cos)
    agent = hits.agent[hit]
    track = scenario.agents.track_id[np.maximum(agent, 0)]
    instance = np.where(agent >= 0, track + 1, 0).astype(np.int64)

    # texture coordinates: the map for the static world, the box frame for an agent
    p_tex, n_tex = p_map.copy(), n.copy()
    on_agent = np.flatnonzero(agent >= 0)
    T_box_now = np.zeros((len(on_agent), 4, 4))
    for a in np.unique(agent[on_agent]):
        T_box_now[agent[on_agent] == a] = hits.T_map_from_box[int(a)]
    if len(on_agent):
        Ti = invert_se3(T_box_now)
        p_tex[on_agent] = np.einsum("kij,kj->ki", Ti[:, :3, :3], p_map[on_agent]) + Ti[:, :3, 3]
        n_tex[on_agent] = np.einsum("kij,kj->ki", Ti[:, :3, :3], n[on_agent])
    fx = float(K[0, 0])
    footprint = (r / (fx * np.maximum(cos, 0.2))).astype(np.float32)
    colour = texture.albedo(hits.material[hit], p_tex, n_tex, footprint, instance)
    sun = config.sun_map
    lambert = np.maximum(n[:, 0] * sun[0] + n[:, 1] * sun[1] + n[:, 2] * sun[2], 0.0)
    light = config.ambient * (0.8 + 0.2 * n[:, 2]) + config.sun * lambert
    colour *= light.astype(np.float32)[:, None]
    haze = (1.0 - np.exp(-r / config.haze_m)).astype(np.float32)[:, None]
    colour += (np.asarray(_SKY_HORIZON, np.float32) - colour) * haze
    rgb = _sky(dirs)
    rgb[hit] = colour
    image = np.clip(np.rint(rgb), 0, 255).astype(np.uint8).reshape(h, w, 3)
    if not with_truth:
        return image, None

    depth = np.full(n_pix, np.inf, dtype=np.float32)
    depth[hit] = (r * dirs_cam[hit, 2]).astype(np.float32)
    inst_img = np.zeros(n_pix, dtype=np.int32)
    inst_img[hit] = instance
    moving = np.zeros(n_pix, dtype=bool)
    box_local = None
    if len(on_agent):
        Ti = invert_se3(T_box_now)
        box_local = p_tex[on_agent]
        ids = agent[on_agent]
        # world speed of the surface point, as flowcore.sim.truth (forward difference)
        p_h = _ride(scenario, ids, box_local, t + VELOCITY_STEP_S)
        speed = np.sqrt(((p_h - p_map[on_agent]) ** 2).sum(axis=1)) / VELOCITY_STEP_S
        moving[hit[on_agent]] = speed > MOVING_SPEED_MPS
    flow = np.full((2, n_pix), np.nan, dtype=np.float32)
    visible = np.zeros(n_pix, dtype=np.uint8)
    if index < last:
        flow, visible = _next_frame(
            scenario, index, config, calib, dirs_cam, hit, p_map, on_agent, agent, box_local
        )
    return image, CameraGT(
        depth=depth.reshape(h, w),
        flow=flow.reshape(2, h, w),
        visible_next=visible.reshape(h, w),
        moving_mask=(~moving).astype(np.uint8).reshape(h, w),
        instance_id=inst_img.reshape(h, w),
    )


def _ride(scenario: Scenario, ids: np.ndarray, local: np.ndarray, t_abs: float) -> np.ndarray:
    """Map positions at ``t_abs`` of box-frame points ``local`` of agents ``ids`` (truth.py's rule)."""
    p = scenario.agents.poses(t_abs, only=ids)
    Tb = T_map_from_box(p.centre[ids], p.yaw[ids])
    return np.einsum("kij,kj->ki", Tb[:, :3, :3], local) + Tb[:, :3, 3]


def _next_frame(
    scenario: Scenario,
    index: int,
    config: CameraConfig,
    calib: OdometryCalib,
    dirs_cam: np.ndarray,
    hit: np.ndarray,
    p_map: np.ndarray,
    on_agent: np.ndarray,
    agent: np.ndarray,
    box_local: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """(2, N) flow and (N,) visibility of every pixel in frame ``index + 1``."""
    n_pix = len(dirs_cam)
    w, h = config.size_wh
    K = calib.P2[:, :3]
    T_cam_from_lidar = calib.T_cam2_from_lidar
    T_lidar_from_cam = invert_se3(T_cam_from_lidar)
    T_wl = scenario.T_world_from_lidar
    # from the output poses, as flowcore.sim.truth computes a static point's next position
    T_next_from_this = invert_se3(T_wl[index + 1]) @ T_wl[index]
    T_map_from_next = scenario.T_map_from_lidar[index + 1]

    # every pixel's point (or direction, for sky) in the next lidar frame
    p_lidar = apply(invert_se3(scenario.T_map_from_lidar[index]), p_map)
    nxt = apply(T_next_from_this, p_lidar)
    if len(on_agent):
        p_next_map = _ride(scenario, agent[on_agent], box_local, scenario.time_s(index + 1))
        nxt[on_agent] = apply(invert_se3(T_map_from_next), p_next_map)
    sky = np.ones(n_pix, dtype=bool)
    sky[hit] = False
    sky_idx = np.flatnonzero(sky)
    R_sky = T_cam_from_lidar[:3, :3] @ T_next_from_this[:3, :3] @ T_lidar_from_cam[:3, :3]
    q_cam = np.empty((n_pix, 3))
    q_cam[hit] = apply(T_cam_from_lidar, nxt)
    q_cam[sky_idx] = rotate(R_sky, dirs_cam[sky_idx])

    u0 = np.tile(np.arange(w, dtype=np.float64), h)
    v0 = np.repeat(np.arange(h, dtype=np.float64), w)
    flow = np.full((2, n_pix), np.nan, dtype=np.float32)
    z = q_cam[:, 2]
    front = np.flatnonzero(z > 1e-3)
    uvw = rotate(K, q_cam[front])
    u1, v1 = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    flow[0, front] = (u1 - u0[front]).astype(np.float32)
    flow[1, front] = (v1 - v0[front]).astype(np.float32)
    inside = (u1 >= -0.5) & (u1 < w - 0.5) & (v1 >= -0.5) & (v1 < h - 0.5)
    cand = front[inside]

    # visibility: a ray from the next camera to the point's next position (sky: far away)
    T_map_from_cam_next = T_map_from_next @ T_lidar_from_cam
    o_next = T_map_from_cam_next[:3, 3]
    target = np.empty((len(cand), 3))
    dist = np.empty(len(cand))
    is_sky = sky[cand]
    pts = np.flatnonzero(~is_sky)
    # pixel -> its position among the hits
    pos_in_hit = np.full(n_pix, -1, dtype=np.int64)
    pos_in_hit[hit] = np.arange(len(hit))
    q_map = apply(T_map_from_next, nxt[pos_in_hit[cand[pts]]])
    dv = q_map - o_next
    dist[pts] = np.sqrt((dv * dv).sum(axis=1))
    target[pts] = dv / np.maximum(dist[pts], 1e-9)[:, None]
    sk = np.flatnonzero(is_sky)
    target[sk] = rotate(T_map_from_cam_next[:3, :3], q_cam[cand[sk]])
    target[sk] /= np.sqrt((target[sk] ** 2).sum(axis=1))[:, None]
    dist[sk] = config.max_range_m
    # stop just short of the point (float32 casting is good to ~1e-5 of the range)
    reach = np.where(is_sky, dist, np.maximum(dist * (1.0 - 2e-4) - 0.01, 0.0)).astype(np.float32)
    blocked = cast_world(
        scenario,
        index + 1,
        scenario.time_s(index + 1),
        o_next,
        target.astype(np.float32),
        reach,
    )
    free = blocked.material < 0
    visible = np.zeros(n_pix, dtype=np.uint8)
    visible[cand[free]] = 1
    return flow, visible
