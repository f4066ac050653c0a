"""Arrays the 3D scene draws, in the CURRENT frame's lidar frame (x forward, y left, z up).

Why the current lidar frame: viser ships point clouds as float16 by default and every
geometry buffer as float32, and a KITTI drive reaches kilometres from its first pose,
where float16 steps are metres and float32 steps millimetres. So every array here is
re-expressed relative to the current ego pose in float64 first and only then cast: the
scan, the grid and the boxes live within 60 m of the origin, and the trajectories keep
full precision where the camera looks (near the car). Point clouds are sent as float32.

Only display work happens here (colours, subsampling, frame changes, box edges); every
number drawn comes from the pipeline's :class:`PairResult` or from the sequence.
"""

from __future__ import annotations

import numpy as np

from flowcore.extract.render import level_palette
from flowcore.frame import Boxes
from flowcore.grid.spec import GridSpec
from flowcore.pipeline import PairResult
from flowcore.viz import flow_to_rgb, scalar_to_rgb

HEIGHT_RANGE_M = (-2.5, 1.5)  # lidar-frame z shown by the height colours (road ~ -1.73)
MOVING_RGB = np.array([255, 60, 40], np.uint8)
STATIC_RGB = np.array([170, 170, 170], np.uint8)
OUTSIDE_RGB = np.array([90, 90, 110], np.uint8)

# Rotation taking viser's image-plane axes to the grid's: viser draws an image in its
# node's x-y plane with image columns along +x and image rows along +y (the plane mesh is
# flipped by pi about x); grid columns run along lidar -y and rows along lidar -x
# (flowcore.conventions), so local x -> -y, local y -> -x, local z -> -z.
R_LIDAR_FROM_IMAGE_PLANE = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def wxyz_from_R(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion w, x, y, z (Shepperd's method, w >= 0)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
        )
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 0.0))
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def yaw_wxyz(yaw_rad: float) -> np.ndarray:
    return np.array([np.cos(yaw_rad / 2.0), 0.0, 0.0, np.sin(yaw_rad / 2.0)])


def subsample(n: int, max_count: int) -> np.ndarray:
    """Indices of at most ``max_count`` of ``n`` items, evenly strided (deterministic)."""
    if n <= max_count:
        return np.arange(n)
    return np.linspace(0, n - 1, max_count).round().astype(np.int64)


def scan_points(points_lidar: np.ndarray, *, max_points: int = 80_000) -> np.ndarray:
    """(N, >=3) scan -> (M, 3) float32 xyz, M <= max_points, non-finite points dropped."""
    pts = np.asarray(points_lidar)[:, :3]
    pts = pts[np.isfinite(pts).all(axis=1)]
    return pts[subsample(len(pts), max_points)].astype(np.float32)


def height_colours(xyz: np.ndarray) -> np.ndarray:
    return scalar_to_rgb(xyz[:, 2], vmin=HEIGHT_RANGE_M[0], vmax=HEIGHT_RANGE_M[1], cmap="turbo")


def motion_colours(xyz: np.ndarray, motion_mask: np.ndarray, spec: GridSpec) -> np.ndarray:
    """Per point: red where the point's cell is moving (mask < 0.5), grey where static."""
    row, col, inside = spec.xy_to_index(xyz[:, :2])
    out = np.tile(OUTSIDE_RGB, (len(xyz), 1))
    moving = np.zeros(len(xyz), bool)
    moving[inside] = motion_mask[row[inside], col[inside]] < 0.5
    out[inside] = STATIC_RGB
    out[moving] = MOVING_RGB
    return out


def level_colours(xyz: np.ndarray, level_map: np.ndarray, spec: GridSpec) -> np.ndarray:
    """Per point: the colour of its cell's extraction level (flowcore.extract.render; level
    0 grey, each moving level its own colour), dim blue-grey in no level or off the grid."""
    row, col, inside = spec.xy_to_index(xyz[:, :2])
    out = np.tile(OUTSIDE_RGB, (len(xyz), 1))
    lab = np.full(len(xyz), -1, np.int64)
    lab[inside] = level_map[row[inside], col[inside]]
    has = lab >= 0
    if has.any():
        palette = level_palette(int(lab.max()) + 1)
        out[has] = palette[lab[has] + 2]
    return out


def flow_arrows(
    result: PairResult, *, z_m: float, max_arrows: int = 1500
) -> tuple[np.ndarray, np.ndarray]:
    """Compensated-flow arrows on moving, occupied cells, in the current (frame 2) lidar frame.

    An arrow goes from where the cell's content would be if it were static (x1 + motion
    flow) to where the network says it is (x1 + scene flow): its length is the compensated
    flow, the object's own motion. Returns (K, 2, 3) float32 segments and (K, 2, 3) uint8
    colours (the flow's HSV colour).
    """
    spec = result.spec
    moving = (result.motion_mask < 0.5) & result.occupancy_1
    rows, cols = np.nonzero(moving)
    keep = subsample(len(rows), max_arrows)
    rows, cols = rows[keep], cols[keep]
    base = np.stack([cols, rows], axis=-1).astype(np.float64)
    start = base + result.motion_flow[:, rows, cols].T
    end = base + result.flow_fw[:, rows, cols].T
    seg = np.empty((len(rows), 2, 3))
    seg[:, 0, :2] = spec.colrow_to_xy(start)
    seg[:, 1, :2] = spec.colrow_to_xy(end)
    seg[:, :, 2] = z_m
    rgb = flow_to_rgb(result.compensated_flow[:, rows, cols][:, None, :])[0]
    colours = np.repeat(rgb[:, None, :], 2, axis=1)
    return seg.astype(np.float32), colours


_UNIT_CORNERS = np.array(
    [[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)],
    dtype=np.float64,
)
_EDGES = np.array(
    [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1],
    dtype=np.int64,
)  # the 12 pairs of corners that differ in one coordinate


def box_segments(boxes: Boxes) -> np.ndarray:
    """(12 K, 2, 3) float32 edges of K boxes (centre, l w h, yaw about z)."""
    if len(boxes) == 0:
        return np.zeros((0, 2, 3), np.float32)
    corners = _UNIT_CORNERS[None] * boxes.size_lwh[:, None, :]  # (K, 8, 3) box frame
    c, s = np.cos(boxes.yaw_rad), np.sin(boxes.yaw_rad)
    x = c[:, None] * corners[..., 0] - s[:, None] * corners[..., 1]
    y = s[:, None] * corners[..., 0] + c[:, None] * corners[..., 1]
    world = np.stack([x, y, corners[..., 2]], axis=-1) + boxes.centre_lidar[:, None, :]
    return world[:, _EDGES].reshape(-1, 2, 3).astype(np.float32)


def to_frame(T_b_from_a: np.ndarray, positions_a: np.ndarray) -> np.ndarray:
    """(K, 3) positions in frame a -> frame b, in float64, cast to float32 last."""
    p = np.asarray(positions_a, dtype=np.float64)
    T = np.asarray(T_b_from_a, dtype=np.float64)
    return (p @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def polyline(positions: np.ndarray) -> np.ndarray:
    """(K, 3) -> (K-1, 2, 3) consecutive segments."""
    p = np.asarray(positions)
    if len(p) < 2:
        return np.zeros((0, 2, 3), np.float32)
    return np.stack([p[:-1], p[1:]], axis=1).astype(np.float32)
