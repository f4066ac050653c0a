"""Recursive moving-object extraction on a camera flow, on the geometric level (paper Sec. IV).

The paper: "The inverse of the reference mask is stacked to the encoder input and the
motion is estimated a second time. In that manner object motion can be extracted and the
part that does not belong to the moving object will be extracted by the inlier
probabilities. This scheme may be applied in a recursive manner for any number of
objects, using the outliers of the previous step as input for the next step." No backend
is trained here (docs/camera_pipeline.md), so the network's motion estimate is replaced
by its geometric counterpart, the same recursion with calibrated two-view fits:

- level 0: :func:`flowcore.camera.odometry.five_point_motion` on every weighted pixel
  (RANSAC + refinement) is the ego motion, T_cam_2_from_1 up to scale; its inliers
  (epipolar error below ``inlier_threshold_px``) are the static world, the "reference
  mask" of that level;
- level k >= 1: the outliers of all earlier levels (the inverse masks) are split into
  8-connected components (after closing gaps of ``merge_gap_px``); the largest component
  whose five-point fit keeps at least ``min_pixels`` inliers gives the level: its motion
  is the object's rigid motion relative to the camera (another essential matrix: the
  camera is calibrated, so an object's pixels obey x2^T K^-T [t_k]_x R_k K^-1 x1 = 0 for
  its own (R_k, t_k)), its mask those inliers; they leave the outlier pool, the rest of
  the component stays in it, a component that yields no level is dropped;
- stop after ``depth`` levels, or early (reason recorded) when fewer than ``min_pixels``
  outliers remain or no component yields a level.

Limits of the geometry (measured, docs/camera_pipeline.md): an object moving parallel to
the ego's translation (a car ahead in the same lane, oncoming traffic on a straight road)
moves along its epipolar lines; the epipolar error cannot see it and it stays in level 0.
A small object's essential matrix is poorly conditioned (narrow field of view); its mask
is still the set of pixels one rigid motion explains.

Depth (issue 20; ``depth_1``, ``depth_2``, ``ground_1`` of :func:`extract_camera_motions`,
made from the pair's lidar scans by :func:`pair_scan_depths` when the config says
``use_scan_depth``, as :data:`ADAPTIVE_CAMERA` does): the epipolar test stays (level 0's
reference mask), and a second test joins it where the scan gives a depth:

- level 0's metric ego motion (R, t in metres) by PnP on its pixels' 3-D points and
  flow-displaced pixels (:func:`flowcore.extract.camera_depth.pnp_motion`); a pixel leaves
  level 0 when its relative depth residual under that motion (image 2's scan depth at
  x1 + flow against the moved point's depth, :func:`~flowcore.extract.camera_depth
  .depth_change_residual`) exceeds ``mad_k`` robust sigmas of level 0's residuals (at
  least ``depth_threshold_rel`` = 1 %). A car ahead at the ego's speed, or an oncoming
  car, keeps its flow on its epipolar line but not its depth;
- a level k >= 1 is fitted on a connected component of the outliers (ground pixels
  excluded: the road's flow and depth are the same at every frame under forward motion)
  by a 3-D rigid fit of its scene points (RANSAC over three-point Kabsch fits,
  :func:`~flowcore.extract.camera_depth.rigid_fit_3d`); its mask is the component's pixels
  that this motion explains (depth residual within the depth threshold, flow residual
  at the pixel's depth within ``max(pnp_threshold_px, 2 x the epipolar threshold)``)
  better than the ego motion does, with the depth-less pixels in its holes;
- it must hold ``min_component_share`` of its component, and its pixels' mean depth
  residual under the ego motion must exceed ``mover_margin`` depth thresholds
  (``mover_evidence="depth"``): without depth evidence a level is a static surface with
  a wrong flow. Components with fewer than ``min_depth_points`` scene points (above the
  scan's field of view) yield no level (``depth_levels_only``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from flowcore.camera.fundamental import dense_epipolar_error
from flowcore.camera.odometry import EssentialFit, five_point_motion, rotation_error_deg
from flowcore.errors import DegenerateInputError
from flowcore.extract.recursive import LevelSequence

_EIGHT = np.ones((3, 3), bool)
# inlier threshold per flow source (px, images at the twin's scale 0.5): the ground-truth
# flow's static pixels lie within 1e-6 px of their lines, DIS's within ~0.7 px (p90), the
# camera network's ("model") taken as DIS's; what ``flowviz extract`` and the app's
# ``POST /api/extract`` use
DEFAULT_THRESHOLD_PX: dict[str, float] = {"gt": 0.1, "dis": 1.0, "model": 1.0}


@dataclass(frozen=True)
class CameraExtractConfig:
    """Settings of the camera extraction (module docstring).

    Attributes:
        inlier_threshold_px: a pixel is an inlier of a motion when its epipolar error is
            below this (pixels of the given images). Default 0.5 px (images at the
            twin's scale 0.5), a middle ground; ``flowviz extract`` uses 0.1 px for the
            ground-truth flow (its static pixels lie within 1e-6 px of their lines, and
            movers near-parallel to the ego are only 0.1-1 px off theirs) and 1.0 px for
            DIS (static median 0.14 px, 90th percentile 0.7 px; docs/camera_pipeline.md).
        ransac_threshold_px: RANSAC's inlier distance inside each five-point fit (0.1 px,
            :func:`flowcore.camera.odometry.five_point_motion`: hypotheses are scored on
            the most precisely tracked pixels; the level's mask uses the threshold above).
        min_pixels: smallest level (and smallest outlier set worth a fit).
        merge_gap_px: outlier pixels separated by at most this many pixels belong to one
            component (binary dilation by half of it, rounded up, then 8-connected labels).
        max_points: correspondences per five-point fit (random subsample with ``seed``).
        refine: least-squares refinement of each five-point fit.
        seed: seed of the subsamples and of RANSAC.
        threshold_mode: "fixed" (``inlier_threshold_px``) or "mad": the threshold of
            every level is ``mad_k`` robust sigmas of level 0's epipolar errors (sigma =
            1.4826 x their median: the MAD of a distance whose signed value is centred
            on 0), clipped to [``inlier_threshold_px``, ``threshold_ceil_px``]; level 0's
            mask is then the paper's reference mask m_ref = 1 - tanh((e / tau)^2) > 1/2
            with tau = threshold / 0.741 (the soft threshold's half-point at the
            adaptive threshold), e the epipolar error under ``reference`` (issue 20).
        mad_k: that multiple of sigma.
        threshold_ceil_px: the largest adaptive threshold.
        reference: the fundamental matrix of level 0's reference mask: "five_point"
            (the calibrated ego fit's) or "eight_point" (the paper's: RANSAC + 8-point
            refits, :func:`flowcore.camera.fundamental.fit_fundamental`).
        coherence: spatial coherence of the levels k >= 1
            (:func:`flowcore.extract.adaptive.coherent_mask`), and no level whose pixels'
            mean epipolar error under level 0's motion is at most ``mover_margin``
            thresholds (static pixels with a merely bad flow, not a mover).
        mover_margin: that multiple.
        use_scan_depth: the pair-level callers (:func:`flowcore.camera.pair.camera_pair`,
            ``flowviz bench extract``) project the two frames' lidar scans into the
            images and pass the depths to :func:`extract_camera_motions`, which then
            adds the depth test (module docstring, "Depth"). Given depths are used
            whatever this says.
        depth_threshold_rel: the depth test's threshold on the relative depth residual
            (fixed mode), the floor of the adaptive one (``threshold_mode="mad"``:
            ``mad_k`` robust sigmas of level 0's residuals, at most
            ``depth_threshold_ceil_rel``).
        depth_threshold_ceil_rel: that ceiling.
        depth_window_px: the residual's search window around x1 + flow
            (:func:`flowcore.extract.camera_depth.depth_change_residual`).
        pnp_threshold_px: RANSAC's reprojection distance of the metric ego fit (PnP).
        min_depth_points: a component needs this many pixels with both depths for its
            3-D rigid fit; with fewer it gets the five-point fit, or, with
            ``depth_levels_only`` (default), yields no level: where the scan sees, the
            epipolar test alone was measured to give almost only static pixels with a
            wrong flow (DIS: precision 0 on twin 09, docs/extract.md).
        mover_evidence: with depths, what the mover margin measures of a level's pixels
            under the ego motion: "depth_or_flow" (the larger of the relative depth
            residual and the flow residual at the pixel's depth, each in its threshold)
            or "depth" (the depth residual alone: a wrong flow on a textureless surface
            does not make a mover).
        min_component_share: with depths, a level must hold at least this share of the
            connected outlier component it was fitted on: the motion of an object
            explains most of its component, while a rigid motion that explains a small
            piece of a large set of outliers is one of many local fits to a wrong flow
            (measured on twin 08: 4-33 % for static pixels with a wrong DIS flow, 50-96 %
            for movers).
    """

    inlier_threshold_px: float = 0.5
    ransac_threshold_px: float = 0.1
    min_pixels: int = 50
    merge_gap_px: int = 2
    max_points: int = 4000
    refine: bool = True
    seed: int = 0
    threshold_mode: str = "fixed"
    mad_k: float = 3.0
    threshold_ceil_px: float = 3.0
    reference: str = "five_point"
    coherence: bool = False
    mover_margin: float = 3.0
    use_scan_depth: bool = False
    depth_threshold_rel: float = 0.01
    depth_threshold_ceil_rel: float = 0.1
    depth_window_px: int = 1
    pnp_threshold_px: float = 1.0
    min_depth_points: int = 20
    depth_levels_only: bool = True
    mover_evidence: str = "depth"
    min_component_share: float = 0.4

    def __post_init__(self) -> None:
        if self.threshold_mode not in ("fixed", "mad"):
            raise ValueError(
                f"threshold_mode must be 'fixed' or 'mad', got {self.threshold_mode!r}"
            )
        if self.reference not in ("five_point", "eight_point"):
            raise ValueError(
                f"reference must be 'five_point' or 'eight_point', got {self.reference!r}"
            )
        if not self.mad_k > 0 or not self.threshold_ceil_px >= self.inlier_threshold_px:
            raise ValueError(
                f"need mad_k > 0 and threshold_ceil_px >= inlier_threshold_px, got "
                f"{self.mad_k}, {self.threshold_ceil_px}"
            )
        for name in ("inlier_threshold_px", "ransac_threshold_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.min_pixels < 8:
            raise ValueError(f"min_pixels must be >= 8, got {self.min_pixels}")
        if not 0 < self.depth_threshold_rel <= self.depth_threshold_ceil_rel:
            raise ValueError(
                f"need 0 < depth_threshold_rel <= depth_threshold_ceil_rel, got "
                f"{self.depth_threshold_rel}, {self.depth_threshold_ceil_rel}"
            )
        if self.mover_evidence not in ("depth", "depth_or_flow"):
            raise ValueError(
                f"mover_evidence must be 'depth' or 'depth_or_flow', got {self.mover_evidence!r}"
            )
        if not 0 <= self.min_component_share <= 1:
            raise ValueError(
                f"min_component_share must be in [0, 1], got {self.min_component_share}"
            )
        if self.depth_window_px < 0 or self.min_depth_points < 3 or not self.pnp_threshold_px > 0:
            raise ValueError(
                f"need depth_window_px >= 0, min_depth_points >= 3, pnp_threshold_px > 0, got "
                f"{self.depth_window_px}, {self.min_depth_points}, {self.pnp_threshold_px}"
            )
        if self.merge_gap_px < 0 or self.max_points < 8:
            raise ValueError(
                f"need merge_gap_px >= 0 and max_points >= 8, got {self.merge_gap_px}, "
                f"{self.max_points}"
            )


ADAPTIVE_CAMERA = CameraExtractConfig(
    threshold_mode="mad",
    inlier_threshold_px=0.1,
    coherence=True,
    use_scan_depth=True,
    mover_margin=2.0,
    min_component_share=0.4,
)
"""The adaptive camera extraction for every flow (issue 20, docs/extract.md): the
threshold from level 0's own epipolar-error spread (floor 0.1 px, the ground truth's
fixed one), the reference mask, the lidar's depth test, spatial coherence."""


@dataclass(frozen=True, eq=False)
class CameraExtractionLevel:
    """One rigid motion and the pixels it explains.

    Attributes:
        index: 0 = ego motion (static world), k >= 1 = the k-th moving object.
        R: (3, 3), t_unit: (3,) T_cam_2_from_1 of the level's points, p2 = R p1 + t in
            camera 2 coordinates (unit t: monocular flow has no scale). For k >= 1 the
            object's motion as the moving camera sees it.
        F: (3, 3) its fundamental matrix.
        mask: (H, W) bool, the level's pixels (its inliers among its candidates).
        n_cells: pixels of ``mask`` (named as the grid levels' count).
        n_inliers: the same (every pixel of a camera level is an inlier).
        mean_residual_px: mean epipolar error over ``mask``.
        n_candidate_cells: pixels the level was fitted on (all weighted pixels for level
            0, the outlier component for the others).
        parallax_px: the fit's median translational flow (small: t not observable).
        t_m: (3,) metric translation of the level's motion where the depths were given
            (level 0: PnP on the scan's depth; k >= 1: the 3-D rigid fit of the
            object's scene points; then ``R`` is that fit's rotation too), else None.
    """

    index: int
    R: np.ndarray
    t_unit: np.ndarray
    F: np.ndarray
    mask: np.ndarray
    n_cells: int
    n_inliers: int
    mean_residual_px: float
    n_candidate_cells: int
    parallax_px: float
    t_m: np.ndarray | None = None

    @property
    def rotation_deg(self) -> float:
        """Rotation angle of R (deg)."""
        return rotation_error_deg(self.R, np.eye(3))

    def relative_rotation(self, ego: CameraExtractionLevel) -> np.ndarray:
        """(3, 3) R_ego^T R: the level's rotation with the ego rotation removed (the
        object's own rotation over the pair, in camera 1's frame). Translations have
        unknown, different scales, so no relative translation exists."""
        return ego.R.T @ self.R


@dataclass(frozen=True, eq=False)
class CameraExtraction(LevelSequence):
    """The levels (a sequence, as :class:`flowcore.extract.Extraction`; the same
    attribute names, so :func:`flowcore.extract.levels_to_rgb` draws it).

    Attributes:
        levels: level 0 (ego motion) first.
        depth: levels asked for.
        stop_reason: None when all ``depth`` levels were found, else why fewer were.
        n_weighted_cells: pixels with a positive weight (those to explain).
        n_unexplained_cells: weighted pixels in no level.
        shape: (H, W) of the image.
        weighted: (H, W) bool, the weighted pixels.
        config: the settings used.
        threshold_px: the inlier threshold used (fixed, or adaptive).
        sigma_px: the robust sigma of level 0's epipolar errors (None when fixed).
        depth_threshold_rel: the depth test's threshold (relative depth residual), None
            without depths; depth_sigma_rel: its robust sigma (None when fixed).
    """

    levels: tuple[CameraExtractionLevel, ...]
    depth: int
    stop_reason: str | None
    n_weighted_cells: int
    n_unexplained_cells: int
    shape: tuple[int, int]
    weighted: np.ndarray
    config: CameraExtractConfig = field(default_factory=CameraExtractConfig)
    threshold_px: float | None = None
    sigma_px: float | None = None
    depth_threshold_rel: float | None = None
    depth_sigma_rel: float | None = None


def _fit(
    flow, K, member: np.ndarray, config: CameraExtractConfig, *, strict: bool = False
) -> EssentialFit | None:
    """The five-point fit of ``member`` pixels; None when degenerate (raised if ``strict``)."""
    try:
        return five_point_motion(
            flow,
            K,
            member,
            threshold_px=config.inlier_threshold_px,
            ransac_threshold_px=config.ransac_threshold_px,
            max_points=config.max_points,
            refine=config.refine,
            seed=config.seed,
        )
    except DegenerateInputError:
        if strict:
            raise
        return None


def _level(index: int, fit: EssentialFit, members: np.ndarray, flow, n_candidate: int, t_m=None):
    err = dense_epipolar_error(flow, fit.F)
    return CameraExtractionLevel(
        index=index,
        R=fit.R,
        t_unit=fit.t_unit,
        F=fit.F,
        mask=members,
        n_cells=int(members.sum()),
        n_inliers=int(members.sum()),
        mean_residual_px=float(err[members].mean()),
        n_candidate_cells=int(n_candidate),
        parallax_px=fit.parallax_px,
        t_m=None if t_m is None else np.asarray(t_m, dtype=np.float64),
    )


def _metric_level(index: int, R, t_m, K, members: np.ndarray, flow, n_candidate: int):
    """A level k >= 1 whose motion is the 3-D rigid fit (R, t_m metres) of its scene points."""
    from flowcore.camera.fundamental import flow_correspondences
    from flowcore.camera.odometry import _parallax, fundamental_np

    n = float(np.linalg.norm(t_m))
    t_unit = t_m / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])
    F = fundamental_np(K, R, t_unit)
    err = dense_epipolar_error(flow, F)
    _, x1, x2 = flow_correspondences(flow, members)
    return CameraExtractionLevel(
        index=index,
        R=np.asarray(R, np.float64),
        t_unit=t_unit,
        F=F,
        mask=members,
        n_cells=int(members.sum()),
        n_inliers=int(members.sum()),
        mean_residual_px=float(np.nanmean(err[members])),
        n_candidate_cells=int(n_candidate),
        parallax_px=_parallax(R, K, x1, x2),
        t_m=np.asarray(t_m, dtype=np.float64),
    )


def _components(pool: np.ndarray, gap: int) -> tuple[np.ndarray, int]:
    radius = (gap + 1) // 2
    grown = ndimage.binary_dilation(pool, _EIGHT, iterations=radius) if radius else pool
    labels, n = ndimage.label(grown, structure=_EIGHT)
    return np.where(pool, labels, 0), n


def extract_camera_motions(
    flow: np.ndarray,
    K: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    depth: int,
    config: CameraExtractConfig = CameraExtractConfig(),
    depth_1: np.ndarray | None = None,
    depth_2: np.ndarray | None = None,
    ground_1: np.ndarray | None = None,
) -> CameraExtraction:
    """Up to ``depth`` rigid motions of a camera flow, level 0 the ego motion.

    Args:
        flow: (2, H, W) flow_2_from_1 in pixels; non-finite pixels get no weight.
        K: (3, 3) intrinsics of the images (pixels).
        weights: (H, W) >= 0, the pixels to explain (default: all finite ones).
        depth: levels wanted, >= 1 (1 = the ego motion only).
        config: thresholds (:class:`CameraExtractConfig`).
        depth_1, depth_2: (H, W) metres, the scans' depth at the pixels of image 1 and
            image 2 (NaN where none, :func:`flowcore.extract.camera_depth.scan_depth_image`);
            both or neither. Given, the depth test joins the epipolar one (module
            docstring, "Depth").
        ground_1: (H, W) bool, image 1's pixels on the ground (no level k >= 1 takes
            them; :func:`flowcore.extract.camera_depth.scan_ground_image`), or None.

    Raises:
        ValueError: shapes or depth wrong.
        DegenerateInputError: no weighted pixel, or no motion fits them.
    """
    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ValueError(f"flow must be (2, H, W), got {flow.shape}")
    shape = flow.shape[1:]
    if not isinstance(depth, (int, np.integer)) or depth < 1:
        raise ValueError(f"depth must be an int >= 1, got {depth!r}")
    if (depth_1 is None) != (depth_2 is None):
        raise ValueError("give both depth_1 and depth_2, or neither")
    depths = None
    if depth_1 is not None:
        depths = (np.asarray(depth_1, np.float64), np.asarray(depth_2, np.float64))
        for d in depths:
            if d.shape != shape:
                raise ValueError(f"depth_1/depth_2 must be (H, W) = {shape}, got {d.shape}")
    weighted = np.isfinite(flow).all(0)
    if weights is not None:
        w = np.asarray(weights)
        if w.shape != shape:
            raise ValueError(f"weights must be (H, W) = {shape}, got {w.shape}")
        weighted &= w > 0
    n_weighted = int(weighted.sum())
    if n_weighted < config.min_pixels:
        raise DegenerateInputError(
            f"camera extraction: {n_weighted} weighted pixel(s) with a flow, need >= "
            f"{config.min_pixels}"
        )
    try:
        ego = _fit(flow, K, weighted, config, strict=True)
    except DegenerateInputError as exc:
        raise DegenerateInputError(f"camera extraction, level 0: {exc}") from None
    if ego is None or not ego.inliers.any():
        raise DegenerateInputError(
            f"camera extraction: no motion fits the {n_weighted} weighted pixel(s)"
        )
    sigma = None
    ego_mask = ego.inliers
    if config.threshold_mode == "mad":
        ego, ego_mask, config, sigma = _adaptive_ego(flow, K, weighted, ego, config)
    test = None
    if depths is not None:
        test = _depth_test(flow, K, depths, ego_mask, config)
        if test is not None:
            ego_mask = ego_mask & ~(test.residual > test.threshold)
    levels = [_level(0, ego, ego_mask, flow, n_weighted, None if test is None else test.t_m)]
    pool = weighted & ~ego_mask
    if ground_1 is not None:
        g = np.asarray(ground_1, bool)
        if g.shape != shape:
            raise ValueError(f"ground_1 must be (H, W) = {shape}, got {g.shape}")
        pool &= ~g
    stop_reason = None
    while len(levels) < depth:
        n_pool = int(pool.sum())
        if n_pool < config.min_pixels:
            stop_reason = (
                f"stopped after {len(levels)} of {depth} levels: {n_pool} outlier pixel(s) "
                f"remain, fewer than min_pixels={config.min_pixels}"
            )
            break
        found = _next_level(len(levels), pool, flow, K, config, levels[0], depths, test)
        if found is None:
            stop_reason = (
                f"stopped after {len(levels)} of {depth} levels: no connected set of the "
                f"{n_pool} remaining outlier pixels has a rigid motion with >= "
                f"{config.min_pixels} inliers"
            )
            break
        levels.append(found)
        pool &= ~found.mask
    return CameraExtraction(
        levels=tuple(levels),
        depth=int(depth),
        stop_reason=stop_reason,
        n_weighted_cells=n_weighted,
        n_unexplained_cells=n_weighted - sum(lv.n_cells for lv in levels),
        shape=(int(shape[0]), int(shape[1])),
        weighted=weighted,
        config=config,
        threshold_px=config.inlier_threshold_px,
        sigma_px=sigma,
        depth_threshold_rel=None if test is None else test.threshold,
        depth_sigma_rel=None if test is None else test.sigma,
    )


@dataclass(frozen=True, eq=False)
class _DepthTest:
    """Level 0's depth test: the metric ego motion (R, t_m), the relative depth residual
    (H, W) (NaN where a depth is unknown), its threshold and robust sigma (None: fixed)."""

    R: np.ndarray
    t_m: np.ndarray
    residual: np.ndarray
    threshold: float
    sigma: float | None


def _depth_test(flow, K, depths, ego_mask, config: CameraExtractConfig) -> _DepthTest | None:
    """The metric ego motion by PnP on level 0's pixels with a depth, and its relative depth
    residual at every pixel; None when PnP finds no motion (the epipolar test alone then)."""
    from flowcore.extract.adaptive import adaptive_threshold
    from flowcore.extract.camera_depth import depth_change_residual, pnp_motion

    d1, d2 = depths
    try:
        pnp = pnp_motion(
            flow,
            d1,
            K,
            ego_mask,
            threshold_px=config.pnp_threshold_px,
            max_points=config.max_points,
            seed=config.seed,
        )
    except DegenerateInputError:
        return None
    res = depth_change_residual(flow, d1, d2, K, pnp.R, pnp.t, window_px=config.depth_window_px)
    thr, sigma = config.depth_threshold_rel, None
    if config.threshold_mode == "mad":
        r = res[ego_mask & np.isfinite(res)]
        sigma = float(1.4826 * np.median(r)) if len(r) else 0.0
        thr = adaptive_threshold(
            sigma,
            k=config.mad_k,
            floor=config.depth_threshold_rel,
            ceil=config.depth_threshold_ceil_rel,
        )
    return _DepthTest(R=pnp.R, t_m=pnp.t, residual=res, threshold=float(thr), sigma=sigma)


def _adaptive_ego(flow, K, weighted, ego: EssentialFit, config: CameraExtractConfig):
    """Level 0 with the threshold from its own residual spread (``threshold_mode="mad"``):
    (fit, mask, the config with the adaptive threshold, sigma)."""
    from dataclasses import replace

    from flowcore.camera.fundamental import fit_fundamental, reference_mask
    from flowcore.extract.adaptive import adaptive_threshold

    for _ in range(2):
        err = dense_epipolar_error(flow, ego.F)[weighted]
        sigma = float(1.4826 * np.median(err[np.isfinite(err)]))
        thr = adaptive_threshold(
            sigma, k=config.mad_k, floor=config.inlier_threshold_px, ceil=config.threshold_ceil_px
        )
        refit = _fit(flow, K, weighted, replace(config, inlier_threshold_px=thr))
        if refit is None:
            break
        ego = refit
    adapted = replace(config, inlier_threshold_px=thr, threshold_mode="fixed")
    F = ego.F
    if config.reference == "eight_point":
        try:
            F = fit_fundamental(
                flow,
                weighted,
                ransac_threshold_px=thr,
                max_points=config.max_points,
                seed=config.seed,
            ).F
        except DegenerateInputError:
            F = ego.F
    e = np.nan_to_num(dense_epipolar_error(flow, F), nan=np.inf)
    # the paper's soft reference mask, its half-point (0.741 tau) at the threshold
    mask = weighted & (reference_mask(e, scale_px=thr / 0.7408) > 0.5)
    return ego, mask, replace(adapted, threshold_mode="mad"), sigma


def _ego_score(flow, ego, test: _DepthTest | None, config: CameraExtractConfig) -> np.ndarray:
    """(H, W) how far each pixel is from the static world, in thresholds: its epipolar
    error under level 0 over the epipolar threshold, or, larger where the depths are known,
    its relative depth residual over the depth threshold."""
    score = dense_epipolar_error(flow, ego.F) / config.inlier_threshold_px
    if test is not None:
        score = np.fmax(score, test.residual / test.threshold)
    return score


def _next_level(
    index: int,
    pool: np.ndarray,
    flow,
    K,
    config: CameraExtractConfig,
    ego=None,
    depths=None,
    test: _DepthTest | None = None,
):
    """The next level from the largest usable component of ``pool``, or None; components
    that yield no level are removed from ``pool`` (in place)."""
    labels, n = _components(pool, config.merge_gap_px)
    if n == 0:
        return None
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    score = None
    for lab in np.argsort(-sizes, kind="stable"):
        if sizes[lab] <= 0:
            break
        member = labels == lab
        if sizes[lab] < config.min_pixels:
            pool &= ~member
            continue
        metric = None
        if test is not None:
            metric = _fit_3d(flow, K, depths, member, config, test)
        if metric is not None:
            mask = metric[2]
        elif test is not None and config.depth_levels_only:
            pool &= ~member
            continue
        else:
            fit = _fit(flow, K, member, config)
            if fit is None or fit.inliers.sum() < config.min_pixels:
                pool &= ~member
                continue
            mask = fit.inliers & member
        if config.coherence:
            from flowcore.extract.adaptive import coherent_mask

            mask = coherent_mask(
                mask, member, min_cells=config.min_pixels, merge_gap=config.merge_gap_px
            )
            if mask.sum() < config.min_pixels:
                pool &= ~member
                continue
            if ego is not None:
                if metric is not None:
                    far = np.nanmean(metric[3][mask])
                else:
                    if score is None:
                        score = _ego_score(flow, ego, test, config)
                    far = np.nanmean(score[mask])
                if far <= config.mover_margin:
                    pool &= ~member
                    continue
        elif mask.sum() < config.min_pixels:
            pool &= ~member
            continue
        if metric is not None:
            return _metric_level(index, metric[0], metric[1], K, mask, flow, int(sizes[lab]))
        return _level(index, fit, mask, flow, int(sizes[lab]))
    return None


def _rigid_cost(flow, K, depths, R, t, threshold_rel: float, flow_px: float) -> np.ndarray:
    """(H, W) how far each pixel is from the metric motion (R, t), in thresholds: the larger
    of its relative depth residual over ``threshold_rel`` and its flow residual (the flow
    the motion predicts at the pixel's depth) over ``flow_px``; NaN without a depth."""
    from flowcore.extract.camera_depth import depth_change_residual, rigid_residual

    d1, d2 = depths
    res = depth_change_residual(flow, d1, d2, K, R, t, window_px=1)
    depth_part = res / threshold_rel
    return np.fmax(depth_part, rigid_residual(flow, d1, K, R, t) / flow_px), depth_part


def _fit_3d(flow, K, depths, member, config: CameraExtractConfig, test: _DepthTest):
    """(R, t_m, mask, ego cost) of a component's 3-D rigid fit on its scene points: the
    mask its pixels that the motion explains (cost <= 1, :func:`_rigid_cost`) better than
    the ego motion does (a far static pixel with a wrong flow fits any motion's depth
    change, 1 m at 100 m being 1 %: it stays with the ego), with the pixels without a
    depth in its holes; None with fewer than ``min_depth_points`` scene points or fewer
    than ``min_pixels`` pixels in the mask."""
    from flowcore.extract.camera_depth import rigid_fit_3d, scene_points

    d1, d2 = depths
    X1, X2, _ = scene_points(flow, d1, d2, K, member)
    if len(X1) < config.min_depth_points:
        return None
    thr = test.threshold
    R, t, _ = rigid_fit_3d(X1, X2, threshold_rel=thr, seed=config.seed)
    flow_px = max(config.pnp_threshold_px, 2.0 * config.inlier_threshold_px)
    cost, _ = _rigid_cost(flow, K, depths, R, t, thr, flow_px)
    ego_cost, ego_depth = _rigid_cost(flow, K, depths, test.R, test.t_m, thr, flow_px)
    if config.mover_evidence == "depth":
        ego_cost_for_margin = ego_depth
    else:
        ego_cost_for_margin = ego_cost
    mask = member & (cost <= 1.0) & ~(ego_cost <= cost)
    # the pixels without a depth between them (holes of the closed mask) join it
    radius = max((config.merge_gap_px + 1) // 2, 1)
    filled = ndimage.binary_fill_holes(ndimage.binary_closing(mask, _EIGHT, iterations=radius))
    mask |= filled & member & ~np.isfinite(cost)
    if mask.sum() < max(config.min_pixels, config.min_component_share * member.sum()):
        return None
    return R, t, mask, ego_cost_for_margin


def pair_scan_depths(frame_1, frame_2, K: np.ndarray, shape: tuple[int, int]) -> dict:
    """The scans' inputs of :func:`extract_camera_motions` for a pair, as keyword
    arguments: ``depth_1``, ``depth_2`` (H, W) metres, each frame's lidar scan projected
    into its image with the frames' calibration (``T_cam2_from_lidar``; KITTI's
    ``Tr_velo_cam`` and ``P2``; :func:`flowcore.extract.camera_depth.scan_depth_image`),
    and ``ground_1`` (H, W) bool, image 1's ground pixels
    (:func:`flowcore.extract.camera_depth.scan_ground_image`).

    Raises:
        ValueError: a frame without its camera calibration.
    """
    from flowcore.extract.camera_depth import scan_depth_image, scan_ground_image

    out = {}
    for name, f in (("depth_1", frame_1), ("depth_2", frame_2)):
        if f.T_cam2_from_lidar is None:
            raise ValueError(f"frame {f.index} has no camera calibration")
        out[name] = scan_depth_image(f.points_lidar, f.T_cam2_from_lidar, K, shape)
    out["ground_1"] = scan_ground_image(frame_1.points_lidar, frame_1.T_cam2_from_lidar, K, shape)
    return out
