"""Ground-truth motions of a camera frame pair (the twin: poses, boxes, ``CameraGT``).

- Ego: T_cam_2_from_1 = T_cam_from_lidar inv(T_world_from_lidar_2) T_world_from_lidar_1
  T_lidar_from_cam, the motion the twin's camera flow of static points follows
  (docs/camera.md, "Flow").
- Agents: the twin moves an agent's surface points with its box (docs/camera.md), so an
  agent's points obey T_lidar_2_from_1(agent) = T_lidar_from_box(2) inv(T_lidar_from_box(1))
  with the boxes of the same track in the two frames' lidar frames (centre, yaw about
  lidar z); in the camera, T_cam_from_lidar that T_lidar_from_cam. Its translation is
  relative to the moving camera (a car driving along with the ego has ~ identity).
"""

from __future__ import annotations

import numpy as np

from flowcore.camera.odometry import camera_motion_from_lidar
from flowcore.conventions import invert_se3
from flowcore.errors import FlowvizError
from flowcore.frame import Boxes, Frame


def ego_lidar_motion(frame_1: Frame, frame_2: Frame) -> np.ndarray:
    """(4, 4) T_lidar_2_from_1 = inv(T_world_from_lidar_2) T_world_from_lidar_1.

    Raises:
        FlowvizError: a frame without a pose (a KITTI sequence without poses).
    """
    for f in (frame_1, frame_2):
        if f.T_world_from_lidar is None:
            raise FlowvizError(
                f"frame {f.index} has no pose: the camera odometry takes its scale (|t| of "
                "each pair) from the sequence's poses, which this sequence lacks"
            )
    return invert_se3(frame_2.T_world_from_lidar) @ frame_1.T_world_from_lidar


def ego_camera_motion(frame_1: Frame, frame_2: Frame) -> np.ndarray:
    """(4, 4) T_cam_2_from_1 of camera 2 (``Frame.T_cam2_from_lidar``)."""
    if frame_1.T_cam2_from_lidar is None:
        raise ValueError(f"frame {frame_1.index} has no camera calibration")
    return camera_motion_from_lidar(ego_lidar_motion(frame_1, frame_2), frame_1.T_cam2_from_lidar)


def T_lidar_from_box(centre: np.ndarray, yaw_rad: float) -> np.ndarray:
    """(4, 4) pose of a box (centre (3,), yaw about lidar z) in the lidar frame."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = centre
    return T


def agent_camera_motions(
    boxes_1: Boxes, boxes_2: Boxes, T_cam_from_lidar: np.ndarray
) -> dict[int, np.ndarray]:
    """instance id (track id + 1, as ``CameraGT.instance_id``) -> (4, 4) T_cam_2_from_1 of
    that agent's points, for every track in both frames (module docstring)."""
    index_2 = {int(k): j for j, k in enumerate(boxes_2.track_id) if k >= 0}
    out: dict[int, np.ndarray] = {}
    for j, k in enumerate(boxes_1.track_id):
        k = int(k)
        if k < 0 or k not in index_2:
            continue
        i2 = index_2[k]
        T1 = T_lidar_from_box(boxes_1.centre_lidar[j], float(boxes_1.yaw_rad[j]))
        T2 = T_lidar_from_box(boxes_2.centre_lidar[i2], float(boxes_2.yaw_rad[i2]))
        out[k + 1] = camera_motion_from_lidar(T2 @ invert_se3(T1), T_cam_from_lidar)
    return out
