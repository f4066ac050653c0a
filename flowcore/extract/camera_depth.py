"""Lidar depth at camera pixels, and the rigid flow it predicts (issue 20, camera part).

The epipolar distance cannot see an object that moves along its epipolar lines (a car
ahead in the same lane, oncoming traffic on a straight road): its flow stays on the line
the ego motion gives. With the depth of a pixel the line becomes a point: a static pixel
x1 at depth Z lands at x2 = pi(K (R Z K^-1 x1 + t)) for the metric ego motion (R, t), so
a mover departs from that point even along the line. The scan gives the depth:

- :func:`scan_depth_image`: the velodyne points projected into the image (the calibration
  ``T_cam_from_lidar`` and ``K``, as KITTI's ``Tr_velo_cam`` and ``P2``), the nearest point
  per pixel, points hidden behind a nearer one close by dropped (the lidar sits ~0.3 m
  behind the camera and sees around edges the camera does not), and the gaps between the
  scan rings filled: along each column, linearly in inverse depth between the scanned
  pixels above and below (exact on a plane, whose inverse depth is affine in the pixel,
  so the road between two rings gets its own depth, not a ring's) where they are at most
  ``max_gap_rows`` apart and their depths agree within ``interp_rel``; elsewhere from the
  nearest scanned pixel within ``fill_px``;
- :func:`scan_ground_image`: which pixels see the ground (scan points within
  ``OBSTACLE_MIN_HEIGHT_M`` of the grid's ground estimate, :mod:`flowcore.grid.ground`;
  the grid's own obstacle-cell rule): a level k >= 1 is an object, not the road, whose
  flow and depth under forward motion are the same at every frame (a textureless road
  where the flow says "zero" fits a motion at the camera's speed as well as the ego's);
- :func:`rigid_flow`: (2, H, W) the flow of static points at that depth under (R, t);
- :func:`pnp_motion`: the metric (R, t) of a set of pixels from their 3-D points (depth)
  and their flow-displaced pixels (OpenCV's PnP in RANSAC, refined by Levenberg-Marquardt
  on the inliers) - the ego motion for level 0, an object's motion for a level k >= 1.

Frames: camera coordinates of :mod:`flowcore.camera.geometry` (x right, y down, z
forward); (R, t) is T_cam_2_from_1, p2 = R p1 + t in metres. Pixel (r, c) is at (u, v) =
(c, r), as :class:`flowcore.frame.CameraGT`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from flowcore.errors import DegenerateInputError


def scan_depth_image(
    points_lidar: np.ndarray,
    T_cam_from_lidar: np.ndarray,
    K: np.ndarray,
    shape: tuple[int, int],
    *,
    fill_px: int = 2,
    max_gap_rows: int = 8,
    interp_rel: float = 0.25,
    occlusion_px: int = 2,
    occlusion_rel: float = 0.1,
    min_depth_m: float = 0.5,
) -> np.ndarray:
    """(H, W) float64 depth (camera z, metres) of the scan at each pixel, NaN where none.

    Args:
        points_lidar: (N, >=3) x, y, z in the lidar frame.
        T_cam_from_lidar: (4, 4) lidar -> camera; K: (3, 3) intrinsics of the image.
        shape: (H, W) of the image.
        fill_px: a pixel without a point (and no interpolation) takes the depth of the
            nearest scanned pixel within this distance (0: no filling).
        max_gap_rows, interp_rel: the column interpolation's largest gap (rows) and
            largest relative depth difference of its two ends (0 rows: none).
        occlusion_px, occlusion_rel: a point is dropped when a point within
            ``occlusion_px`` pixels is nearer by more than ``occlusion_rel`` of its depth.
        min_depth_m: points nearer to the camera are dropped.
    """
    pts = np.asarray(points_lidar, dtype=np.float64)[:, :3]
    T = np.asarray(T_cam_from_lidar, dtype=np.float64)
    h, w = int(shape[0]), int(shape[1])
    pc = pts @ T[:3, :3].T + T[:3, 3]
    pc = pc[pc[:, 2] > min_depth_m]
    uvw = pc @ np.asarray(K, dtype=np.float64).T
    c = np.round(uvw[:, 0] / uvw[:, 2]).astype(np.int64)
    r = np.round(uvw[:, 1] / uvw[:, 2]).astype(np.int64)
    ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    sparse = np.full((h, w), np.inf)
    np.minimum.at(sparse, (r[ok], c[ok]), pc[ok, 2])
    if occlusion_px > 0:
        near = ndimage.minimum_filter(
            sparse, size=2 * occlusion_px + 1, mode="constant", cval=np.inf
        )
        sparse[sparse > near * (1.0 + occlusion_rel)] = np.inf
    has = np.isfinite(sparse)
    if not has.any():
        return np.full((h, w), np.nan)
    depth = sparse.copy()
    if fill_px > 0:
        dist, (ri, ci) = ndimage.distance_transform_edt(~has, return_indices=True)
        near = sparse[ri, ci]
        near[dist > fill_px] = np.inf
        depth = np.where(has, sparse, near)
    if max_gap_rows > 0:
        interp = _column_interpolation(sparse, has, max_gap_rows, interp_rel)
        depth = np.where(~has & np.isfinite(interp), interp, depth)
    return np.where(np.isfinite(depth), depth, np.nan)


def _column_interpolation(sparse, has, max_gap_rows: int, interp_rel: float) -> np.ndarray:
    """(H, W) inverse-depth interpolation between the scanned pixels above and below in
    each column (inf where none applies; :func:`scan_depth_image`)."""
    h, w = sparse.shape
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    up = np.maximum.accumulate(np.where(has, rows, -1), axis=0)
    down = np.flip(np.minimum.accumulate(np.flip(np.where(has, rows, h), 0), axis=0), 0)
    ok = (up >= 0) & (down < h) & (down - up <= max_gap_rows) & (down > up)
    cols = np.broadcast_to(np.arange(w)[None, :], (h, w))
    za = sparse[np.clip(up, 0, h - 1), cols]
    zb = sparse[np.clip(down, 0, h - 1), cols]
    with np.errstate(invalid="ignore", divide="ignore"):
        ok &= np.abs(za - zb) <= interp_rel * np.minimum(za, zb)
        a = (rows - up) / np.maximum(down - up, 1)
        out = 1.0 / ((1.0 - a) / za + a / zb)
    return np.where(ok, out, np.inf)


GROUND_GRID = (100.0, 0.5)  # extent_m, cell_m of the ground estimate (50 m ahead)


def point_heights(points_lidar: np.ndarray) -> np.ndarray:
    """(N,) height (m) of each point above the grid's ground estimate
    (:func:`flowcore.grid.ground.estimate_ground_z` on a 100 m grid of 0.5 m cells), NaN
    outside that grid."""
    from flowcore.grid.ground import estimate_ground_z
    from flowcore.grid.spec import GridSpec

    spec = GridSpec(extent_m=GROUND_GRID[0], cell_m=GROUND_GRID[1])
    pts = np.asarray(points_lidar, dtype=np.float64)
    flat, inside = spec.xy_to_flat_index(pts[:, 0].copy(), pts[:, 1].copy())
    n = spec.size * spec.size
    z_min = np.full(n, np.inf, dtype=np.float32)
    np.minimum.at(z_min, flat[inside], pts[inside, 2].astype(np.float32))
    ground = estimate_ground_z(z_min.reshape(spec.shape), spec).ravel()
    out = np.full(len(pts), np.nan)
    out[inside] = pts[inside, 2] - ground[flat[inside]]
    return out


def scan_ground_image(
    points_lidar: np.ndarray,
    T_cam_from_lidar: np.ndarray,
    K: np.ndarray,
    shape: tuple[int, int],
    *,
    min_height_m: float | None = None,
    fill_px: int = 8,
    min_depth_m: float = 0.5,
) -> np.ndarray:
    """(H, W) bool: pixels whose nearest scan point (the nearest scanned pixel within
    ``fill_px``, so that the road between the rings is ground too) lies less than
    ``min_height_m`` (default: the grid's obstacle height, 0.3 m) above the ground."""
    from flowcore.extract.flows import OBSTACLE_MIN_HEIGHT_M

    thr = OBSTACLE_MIN_HEIGHT_M if min_height_m is None else min_height_m
    pts = np.asarray(points_lidar, dtype=np.float64)[:, :3]
    hgt = point_heights(pts)
    T = np.asarray(T_cam_from_lidar, dtype=np.float64)
    h, w = int(shape[0]), int(shape[1])
    pc = pts @ T[:3, :3].T + T[:3, 3]
    front = pc[:, 2] > min_depth_m
    pc, hgt = pc[front], hgt[front]
    uvw = pc @ np.asarray(K, dtype=np.float64).T
    c = np.round(uvw[:, 0] / uvw[:, 2]).astype(np.int64)
    r = np.round(uvw[:, 1] / uvw[:, 2]).astype(np.int64)
    ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    order = np.argsort(-pc[ok, 2])  # far first: the nearest point per pixel written last
    rr, cc, gg = r[ok][order], c[ok][order], (hgt[ok][order] < thr)
    has = np.zeros((h, w), bool)
    flag = np.zeros((h, w), bool)
    has[rr, cc] = True
    flag[rr, cc] = gg
    if not has.any():
        return flag
    dist, (ri, ci) = ndimage.distance_transform_edt(~has, return_indices=True)
    return flag[ri, ci] & (dist <= fill_px)


def rigid_flow(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(2, H, W) float64 flow of static points at ``depth`` (H, W) m under T_cam_2_from_1 =
    (R, t): pi(K (R Z K^-1 x1 + t)) - x1; NaN where the depth is unknown or the point
    lands behind camera 2."""
    depth = np.asarray(depth, dtype=np.float64)
    h, w = depth.shape
    K = np.asarray(K, dtype=np.float64)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(h * w)])
    X2 = np.asarray(R, np.float64) @ (rays * depth.ravel()) + np.asarray(t, np.float64)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        x2 = K @ X2
        uu, vv = x2[0] / x2[2], x2[1] / x2[2]
    bad = ~(X2[2] > 1e-6)
    uu[bad] = np.nan
    vv[bad] = np.nan
    return np.stack([uu.reshape(h, w) - u, vv.reshape(h, w) - v])


def rigid_residual(flow: np.ndarray, depth: np.ndarray, K, R, t) -> np.ndarray:
    """(H, W) |flow - rigid_flow(depth, K, R, t)| px, NaN where the depth is unknown."""
    d = np.asarray(flow, np.float64) - rigid_flow(depth, K, R, t)
    return np.hypot(d[0], d[1])


@dataclass(frozen=True, eq=False)
class PnPFit:
    """A metric rigid motion of a set of pixels: R (3, 3), t (3,) metres (T_cam_2_from_1),
    n_points: the correspondences used, n_inliers: those within the RANSAC distance."""

    R: np.ndarray
    t: np.ndarray
    n_points: int
    n_inliers: int


def pnp_motion(
    flow: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    member: np.ndarray,
    *,
    threshold_px: float,
    max_points: int = 4000,
    iterations: int = 200,
    seed: int = 0,
) -> PnPFit:
    """(R, t) of the ``member`` (H, W) bool pixels with a finite flow and depth: their 3-D
    points X1 = Z K^-1 x1 and their pixels x2 = x1 + flow in image 2 (module docstring).

    Raises:
        DegenerateInputError: fewer than 6 such pixels, or PnP fails.
    """
    flow = np.asarray(flow, np.float64)
    depth = np.asarray(depth, np.float64)
    K = np.asarray(K, np.float64)
    ok = member & np.isfinite(depth) & np.isfinite(flow).all(0)
    rr, cc = np.nonzero(ok)
    if len(rr) < 6:
        raise DegenerateInputError(f"PnP: {len(rr)} pixel(s) with depth and flow, need >= 6")
    if len(rr) > max_points:
        sel = np.sort(np.random.default_rng(seed).choice(len(rr), max_points, replace=False))
        rr, cc = rr[sel], cc[sel]
    z = depth[rr, cc]
    x1 = np.stack([cc, rr, np.ones_like(cc)]).astype(np.float64)
    X = (np.linalg.inv(K) @ x1 * z).T
    x2 = np.stack([cc + flow[0, rr, cc], rr + flow[1, rr, cc]], axis=1)
    cv2.setRNGSeed(seed)
    try:
        found, rvec, tvec, inl = cv2.solvePnPRansac(
            X,
            x2,
            K,
            None,
            iterationsCount=iterations,
            reprojectionError=float(threshold_px),
            confidence=0.999,
            flags=cv2.SOLVEPNP_EPNP,
        )
        if not found or inl is None or len(inl) < 6:
            raise DegenerateInputError("PnP: RANSAC found no motion")
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], x2[inl], K, None, rvec, tvec)
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1]
        raise DegenerateInputError(f"PnP: OpenCV failed ({msg})") from None
    R = cv2.Rodrigues(rvec)[0]
    return PnPFit(R=R, t=tvec.ravel().astype(np.float64), n_points=len(rr), n_inliers=len(inl))


def back_project(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(3, H, W) camera points Z K^-1 (u, v, 1) of a (H, W) depth (NaN stays NaN)."""
    depth = np.asarray(depth, dtype=np.float64)
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.linalg.inv(np.asarray(K, np.float64)) @ np.stack(
        [u.ravel(), v.ravel(), np.ones(h * w)]
    )
    return (rays * depth.ravel()).reshape(3, h, w)


def depth_change_residual(
    flow: np.ndarray,
    depth_1: np.ndarray,
    depth_2: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    *,
    window_px: int = 1,
) -> np.ndarray:
    """(H, W) float64 relative depth residual of (R, t) at each frame-1 pixel, NaN where a
    depth is unknown.

    The point X1 = depth_1 K^-1 x1 moved by (R, t) has the depth z' = (R X1 + t)_z in
    camera 2; image 2's scan, at the pixel the flow takes x1 to, sees depth_2. The residual
    is min |depth_2(n) - z'| / z' over the pixels n within ``window_px`` (Chebyshev) of the
    rounded x1 + flow: the window absorbs a pixel's flow error where the depth changes
    fast across the image (the ground at a grazing angle, edges), while a surface whose
    depth changed by other than (R, t) says (a car ahead driving on, an oncoming car) is
    off at every pixel of the window. The flow's direction along the epipolar line thus
    stops mattering: the depth change is measured, not inferred.
    """
    flow = np.asarray(flow, np.float64)
    d2 = np.asarray(depth_2, np.float64)
    h, w = d2.shape
    X1 = back_project(depth_1, K).reshape(3, -1)
    zp = (np.asarray(R, np.float64) @ X1 + np.asarray(t, np.float64)[:, None])[2].reshape(h, w)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    with np.errstate(invalid="ignore"):
        c0 = np.round(u + flow[0])
        r0 = np.round(v + flow[1])
    ok0 = np.isfinite(c0) & np.isfinite(r0) & (zp > 1e-6)
    c0 = np.where(ok0, c0, -(10**6)).astype(np.int64)
    r0 = np.where(ok0, r0, -(10**6)).astype(np.int64)
    best = np.full((h, w), np.inf)
    for dr in range(-window_px, window_px + 1):
        for dc in range(-window_px, window_px + 1):
            rr, cc = r0 + dr, c0 + dc
            inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
            z2 = np.full((h, w), np.nan)
            z2[inside] = d2[rr[inside], cc[inside]]
            with np.errstate(invalid="ignore"):
                best = np.fmin(best, np.abs(z2 - zp))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = best / zp
    out[~np.isfinite(out) | ~np.isfinite(zp)] = np.nan
    return out


def scene_points(flow, depth_1, depth_2, K, member):
    """(N, 3) X1 and (N, 3) X2 of the ``member`` pixels where both depths are known: X1 at
    the pixel, X2 from image 2's depth at the rounded x1 + flow; and their (N,) flat
    pixel indices."""
    flow = np.asarray(flow, np.float64)
    d2 = np.asarray(depth_2, np.float64)
    h, w = d2.shape
    P1 = back_project(depth_1, K)
    rr, cc = np.nonzero(member & np.isfinite(depth_1) & np.isfinite(flow).all(0))
    c2 = np.round(cc + flow[0, rr, cc]).astype(np.int64)
    r2 = np.round(rr + flow[1, rr, cc]).astype(np.int64)
    inside = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
    rr, cc, r2, c2 = rr[inside], cc[inside], r2[inside], c2[inside]
    z2 = d2[r2, c2]
    ok = np.isfinite(z2)
    rr, cc, r2, c2, z2 = rr[ok], cc[ok], r2[ok], c2[ok], z2[ok]
    Kinv = np.linalg.inv(np.asarray(K, np.float64))
    X2 = (Kinv @ np.stack([c2, r2, np.ones_like(c2)]).astype(np.float64) * z2).T
    X1 = P1[:, rr, cc].T
    return X1, X2, rr * w + cc


def kabsch(X1: np.ndarray, X2: np.ndarray, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) minimising sum w |R X1 + t - X2|^2 for (N, 3) point sets."""
    w = np.ones(len(X1)) if weights is None else np.asarray(weights, np.float64)
    w = w / max(w.sum(), 1e-12)
    m1, m2 = w @ X1, w @ X2
    H = ((X1 - m1) * w[:, None]).T @ (X2 - m2)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, m2 - R @ m1


def rigid_fit_3d(
    X1: np.ndarray,
    X2: np.ndarray,
    *,
    threshold_rel: float,
    iterations: int = 64,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC over 3-point Kabsch fits, then Kabsch refits on the inliers: (R, t, inlier
    (N,) bool) of the rigid motion X2 ~ R X1 + t; a point is an inlier when
    |R X1 + t - X2| < ``threshold_rel`` |X2| (the scan's error grows with range).

    Raises:
        DegenerateInputError: fewer than 3 points.
    """
    n = len(X1)
    if n < 3:
        raise DegenerateInputError(f"3-D rigid fit: {n} point(s), need >= 3")
    rng = np.random.default_rng(seed)
    scale = threshold_rel * np.maximum(np.linalg.norm(X2, axis=1), 1e-6)
    best, best_n = None, -1
    for _ in range(iterations):
        s = rng.choice(n, 3, replace=False)
        R, t = kabsch(X1[s], X2[s])
        inl = np.linalg.norm(X1 @ R.T + t - X2, axis=1) < scale
        if inl.sum() > best_n:
            best, best_n = inl, int(inl.sum())
    R, t = kabsch(X1, X2)
    inl = best if best_n >= 3 else np.ones(n, bool)
    for _ in range(5):
        R, t = kabsch(X1[inl], X2[inl])
        new = np.linalg.norm(X1 @ R.T + t - X2, axis=1) < scale
        if new.sum() < 3 or (new == inl).all():
            break
        inl = new
    return R, t, inl
