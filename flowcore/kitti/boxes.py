"""Tracking labels <-> :class:`~flowcore.frame.Boxes` in the lidar frame.

A label box stands upright in rectified camera 0 (y down): its location is the bottom-face
centre and its length axis is ``(cos ry, 0, -sin ry)``. A :class:`Boxes` box stands upright
in the lidar frame, centred, heading ``yaw_rad`` about lidar z. The camera and lidar
verticals differ by the calibration tilt (~1 deg), so the conversion maps the centre
exactly and the heading through its projection onto the lidar x-y plane; the inverse solves
that projection in closed form, so labels -> boxes -> labels and back are exact.
"""

from __future__ import annotations

import numpy as np

from flowcore.frame import Boxes
from flowcore.kitti.calib import T_cam_from_rectcam0
from flowcore.kitti.labels import _CLASS_SET, KITTI_CLASSES, TrackingLabels

NEAR_PLANE_M = 0.1  # corners closer to the camera than this are clipped before projection

# The 12 edges of a box over the corner order of `_label_corners_cam`.
_EDGES = np.array(
    [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
)


def _wrap(angle_rad: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2 * np.pi) - np.pi


def _check_T(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be (4, 4), got {T.shape}")
    return T


def labels_to_boxes(labels: TrackingLabels, T_velo_from_rectcam: np.ndarray) -> Boxes:
    """Boxes in the lidar frame of every label that is not ``DontCare``.

    Args:
        labels: K labels (DontCare rows carry placeholder geometry and are dropped).
        T_velo_from_rectcam: (4, 4) rectified camera 0 into lidar: ``np.linalg.inv`` of
            :attr:`TrackingCalib.T_rectcam_from_velo` for an exact round trip with
            :func:`boxes_to_labels` (its rotation is orthonormal only to ~1e-7).

    Returns:
        Boxes with centre = bottom-face centre lifted by h/2 along camera -y, size (l, w, h)
        and yaw of the heading vector seen in the lidar x-y plane.
    """
    T = _check_T("T_velo_from_rectcam", T_velo_from_rectcam)
    lab = labels.select(labels.type != "DontCare")
    h, w, length = lab.hwl[:, 0], lab.hwl[:, 1], lab.hwl[:, 2]
    centre_cam = lab.xyz_cam - np.column_stack([np.zeros_like(h), h / 2, np.zeros_like(h)])
    centre_lidar = centre_cam @ T[:3, :3].T + T[:3, 3]
    ry = lab.rotation_y
    heading_cam = np.column_stack([np.cos(ry), np.zeros_like(ry), -np.sin(ry)])
    heading_lidar = heading_cam @ T[:3, :3].T
    return Boxes(
        centre_lidar=centre_lidar,
        size_lwh=np.column_stack([length, w, h]),
        yaw_rad=np.arctan2(heading_lidar[:, 1], heading_lidar[:, 0]),
        track_id=lab.track_id.astype(np.int64),
        cls=lab.type.astype(object),
    )


def _rotation_y_of(yaw_rad: np.ndarray, R_velo_from_rectcam: np.ndarray) -> np.ndarray:
    """Inverse of the heading map of :func:`labels_to_boxes`, in closed form.

    The heading of ry in lidar x-y is v(ry) = cos(ry) a - sin(ry) b with a, b the x-y parts of
    the first and third columns of R. It is parallel to d = (cos yaw, sin yaw) when
    n . v = 0 for the normal n = (-sin yaw, cos yaw), i.e. (cos ry, sin ry) ~ (n.b, n.a);
    of the two solutions the one with d . v > 0 points forward.
    """
    a, b = R_velo_from_rectcam[:2, 0], R_velo_from_rectcam[:2, 2]
    d = np.column_stack([np.cos(yaw_rad), np.sin(yaw_rad)])
    n = np.column_stack([-np.sin(yaw_rad), np.cos(yaw_rad)])
    ry = np.arctan2(n @ a, n @ b)
    forward = np.cos(ry) * (d @ a) - np.sin(ry) * (d @ b)
    return _wrap(np.where(forward < 0, ry + np.pi, ry))


def _label_corners_cam(hwl: np.ndarray, xyz_cam: np.ndarray, rotation_y: np.ndarray) -> np.ndarray:
    """(K, 8, 3) corners in rectified camera 0; 0-3 on the bottom face, 4-7 on the top."""
    h, w, length = hwl[:, 0:1], hwl[:, 1:2], hwl[:, 2:3]
    sx = np.array([1, 1, -1, -1, 1, 1, -1, -1]) / 2
    sz = np.array([1, -1, -1, 1, 1, -1, -1, 1]) / 2
    x = length * sx
    y = np.concatenate([np.zeros_like(h).repeat(4, 1), -h.repeat(4, 1)], axis=1)
    z = w * sz
    c, s = np.cos(rotation_y)[:, None], np.sin(rotation_y)[:, None]
    # R_y(ry) = [[c, 0, s], [0, 1, 0], [-s, 0, c]], as in the KITTI devkit
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1) + xyz_cam[:, None, :]


def _image_bboxes(
    corners_cam2: np.ndarray, K: np.ndarray, image_size_wh: tuple[int, int]
) -> np.ndarray:
    """(K, 4) left, top, right, bottom of the projected boxes clipped to the image.

    Edges crossing the near plane are cut there so that boxes beside or partly behind the
    camera get the box of their visible part; (-1, -1, -1, -1) when none of it is in view.
    """
    width, height = image_size_wh
    depth = corners_cam2[..., 2]
    a, b = corners_cam2[:, _EDGES[:, 0]], corners_cam2[:, _EDGES[:, 1]]
    za, zb = depth[:, _EDGES[:, 0]], depth[:, _EDGES[:, 1]]
    crosses = (za - NEAR_PLANE_M) * (zb - NEAR_PLANE_M) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(crosses, (NEAR_PLANE_M - za) / (zb - za), 0.0)
    cuts = a + frac[..., None] * (b - a)
    pts = np.concatenate([corners_cam2, cuts], axis=1)
    valid = np.concatenate([depth >= NEAR_PLANE_M, crosses], axis=1)
    uvw = pts @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[..., :2] / uvw[..., 2:3]
    lo = np.where(valid[..., None], uv, np.inf).min(axis=1)
    hi = np.where(valid[..., None], uv, -np.inf).max(axis=1)
    out = np.column_stack([lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]])
    in_view = (
        valid.any(axis=1)
        & (hi[:, 0] >= 0)
        & (hi[:, 1] >= 0)
        & (lo[:, 0] <= width - 1)
        & (lo[:, 1] <= height - 1)
    )
    out = np.clip(out, 0, [width - 1, height - 1, width - 1, height - 1])
    out[~in_view] = -1.0
    return out


def boxes_to_labels(
    frame_idx: int,
    boxes: Boxes,
    T_rectcam_from_velo: np.ndarray,
    P2: np.ndarray,
    image_size_wh: tuple[int, int],
) -> TrackingLabels:
    """KITTI tracking labels of frame ``frame_idx`` for boxes in the lidar frame.

    The inverse of :func:`labels_to_boxes` for the location, size and rotation_y. alpha is
    rotation_y minus the azimuth of the box centre seen from the lidar, atan2(-y, x): the
    real labels follow this to a median 0.0004 rad (the camera-frame azimuth atan2(x, z)
    only to 0.004 rad). The 2D box is the projection of the 8 corners clipped to the image,
    (-1, -1, -1, -1) for boxes out of view; truncated and occluded are 0.

    Args:
        boxes: K boxes with classes from :data:`KITTI_CLASSES`.
        T_rectcam_from_velo: (4, 4) lidar into rectified camera 0.
        P2: (3, 4) rectified projection of camera 2 (image from rectified camera 0).
        image_size_wh: (width, height) of image 2, px.
    """
    T = _check_T("T_rectcam_from_velo", T_rectcam_from_velo)
    P2 = np.asarray(P2, dtype=np.float64)
    if P2.shape != (3, 4):
        raise ValueError(f"P2 must be (3, 4), got {P2.shape}")
    width, height = (int(v) for v in image_size_wh)
    if width <= 0 or height <= 0:
        raise ValueError(f"image_size_wh must be positive, got {tuple(image_size_wh)}")
    unknown = sorted({str(c) for c in boxes.cls} - _CLASS_SET)
    if unknown:
        raise ValueError(
            f"box classes {unknown} are not KITTI classes ({', '.join(KITTI_CLASSES)})"
        )
    k = len(boxes)
    length, w, h = boxes.size_lwh[:, 0], boxes.size_lwh[:, 1], boxes.size_lwh[:, 2]
    centre_cam = boxes.centre_lidar @ T[:3, :3].T + T[:3, 3]
    xyz_cam = centre_cam + np.column_stack([np.zeros(k), h / 2, np.zeros(k)])
    hwl = np.column_stack([h, w, length])
    # the exact inverse, not the transpose: KITTI's 7-digit calib rotations are orthonormal
    # only to ~1e-7, and the round trip with labels_to_boxes(inv(T)) should be exact
    ry = _rotation_y_of(boxes.yaw_rad, np.linalg.inv(T)[:3, :3])
    t_cam2 = T_cam_from_rectcam0(P2)[:3, 3]
    corners_cam2 = _label_corners_cam(hwl, xyz_cam, ry) + t_cam2
    c = boxes.centre_lidar
    alpha = _wrap(ry - np.arctan2(-c[:, 1], c[:, 0]))
    return TrackingLabels(
        frame=np.full(k, int(frame_idx), dtype=np.int64),
        track_id=np.asarray(boxes.track_id, dtype=np.int64),
        type=np.asarray(boxes.cls, dtype=object),
        truncated=np.zeros(k),
        occluded=np.zeros(k, dtype=np.int64),
        alpha=alpha,
        bbox=_image_bboxes(corners_cam2, P2[:, :3], (width, height)),
        hwl=hwl,
        xyz_cam=xyz_cam,
        rotation_y=ry,
    )
