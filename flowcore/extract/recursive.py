"""Recursive moving-object extraction on a grid map (paper Sec. IV, for grid maps).

The paper extracts the moving objects of a camera image recursively: estimate the
dominant motion, take its outliers, estimate the motion of the outliers, and so on. On a
grid map the same recursion runs on the flow with rigid SE(2) fits:

- level 0: the robust fit (flowcore.extract.fit) of every weighted cell is the ego motion,
  T_2_from_1; its inliers are the static world (and whatever moves with it);
- level k >= 1: the outliers of all previous levels are split into spatially connected
  components (scipy.ndimage.label after closing gaps of ``merge_gap_cells``); the largest
  component whose robust fit keeps at least ``min_cells`` inliers gives the level, and its
  inliers leave the outlier pool (the rest of the component stays in it);
- blended cells: a cell holding points of an object and of the ground (or of two
  objects) shows the mean of their flows, an outlier of both motions; with
  ``assign_blends`` it joins the level whose motion it is nearer to, provided its flow
  lies between that motion's and an earlier level's (see :func:`_blends`), so that a
  level's mask matches the object's cells as the ground truth's majority vote does;
- the recursion stops after ``depth`` levels, or early, with the reason recorded, when
  fewer than ``min_cells`` outlier cells remain or no component yields a level.

Frame of every motion: (R, t) maps the metric x, y of a cell's content in FRAME 1's LIDAR
FRAME to its position in FRAME 2's lidar frame, p2 = R p1 + t (the frame of the flow
f_{2<-1}). Level 0 is thus the estimate of T_2_from_1; level k is the object's motion as
the moving sensor sees it (a car driving along with the ego has R ~ I, t ~ 0). The
object's own motion in frame 1's frame is inv(T_level0) @ T_level_k
(:meth:`ExtractionLevel.relative_to`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from flowcore.errors import DegenerateInputError
from flowcore.extract.adaptive import adaptive_threshold, coherent_mask, robust_sigma
from flowcore.extract.config import ExtractConfig
from flowcore.extract.fit import CellSet, residual_m, robust_fit, seed_from_flow
from flowcore.grid.spec import GridSpec, flow_cells_to_metres

_EIGHT = np.ones((3, 3), bool)


@dataclass(frozen=True, eq=False)
class ExtractionLevel:
    """One rigid motion and the cells it explains.

    Attributes:
        index: 0 = ego motion (static world), k >= 1 = the k-th moving object.
        R: (2, 2) float64 rotation, t_m: (2,) float64 translation in metres, with
            p2 = R p1 + t from frame 1's lidar frame to frame 2's (module docstring).
        mask: (H, W) bool, the level's cells: its inliers and, for k >= 1 with
            ``assign_blends``, the blended cells it is nearest to.
        n_cells: number of True cells of ``mask``.
        n_inliers: cells of ``mask`` whose residual is below the threshold (those fitted).
        mean_residual_cells: mean |R p1 + t - p2| over ``mask``, in cells.
        n_candidate_cells: cells the level was fitted on (all weighted cells for level 0,
            the connected outlier component for the others).
    """

    index: int
    R: np.ndarray
    t_m: np.ndarray
    mask: np.ndarray
    n_cells: int
    n_inliers: int
    mean_residual_cells: float
    n_candidate_cells: int

    @property
    def yaw_deg(self) -> float:
        return float(np.degrees(np.arctan2(self.R[1, 0], self.R[0, 0])))

    @property
    def T_2_from_1(self) -> np.ndarray:
        """(3, 3) homogeneous SE(2) [[R, t], [0, 0, 1]]."""
        T = np.eye(3)
        T[:2, :2], T[:2, 2] = self.R, self.t_m
        return T

    def relative_to(self, ego: ExtractionLevel) -> np.ndarray:
        """(3, 3) inv(T_ego) @ T_self: this level's motion with the ego motion removed,
        in frame 1's lidar frame (the object's own displacement over the frame pair)."""
        return np.linalg.inv(ego.T_2_from_1) @ self.T_2_from_1


class LevelSequence(Sequence):
    """What an extraction's levels offer, for grid and camera extractions alike: the
    subclass (a frozen dataclass) has ``levels`` (each with ``index`` and an (H, W) bool
    ``mask``), ``stop_reason`` and ``shape``."""

    def __len__(self) -> int:
        return len(self.levels)

    def __getitem__(self, i):  # type: ignore[override]
        return self.levels[i]

    def __iter__(self) -> Iterator:
        return iter(self.levels)

    @property
    def stopped_early(self) -> bool:
        return self.stop_reason is not None

    def level_map(self) -> np.ndarray:
        """(H, W) int16: the level index of each cell (pixel), -1 in none."""
        out = np.full(self.shape, -1, np.int16)
        for lvl in self.levels:
            out[lvl.mask] = lvl.index
        return out


@dataclass(frozen=True, eq=False)
class Extraction(LevelSequence):
    """The levels (a sequence: ``len``, indexing and iteration give the levels).

    Attributes:
        levels: level 0 (ego motion) first.
        depth: the number of levels asked for.
        stop_reason: None when all ``depth`` levels were found, else why fewer were.
        n_weighted_cells: cells with a positive weight.
        n_unexplained_cells: weighted cells in no level.
        shape: (H, W) of the grid.
        weighted: (H, W) bool, the cells with a positive weight (those to explain).
        config: the settings used.
        threshold_cells: the inlier threshold used (cells): the fixed one, or the adaptive
            one from level 0's residual spread.
        sigma_cells: the robust sigma (1.4826 MAD) of level 0's residuals (cells); None
            with a fixed threshold.
    """

    levels: tuple[ExtractionLevel, ...]
    depth: int
    stop_reason: str | None
    n_weighted_cells: int
    n_unexplained_cells: int
    shape: tuple[int, int]
    weighted: np.ndarray
    config: ExtractConfig = field(default_factory=ExtractConfig)
    threshold_cells: float | None = None
    sigma_cells: float | None = None


def _check_inputs(flow_cells: np.ndarray, weights: np.ndarray, spec: GridSpec, depth: int):
    flow = np.asarray(flow_cells, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[0] != 2 or flow.shape[1:] != spec.shape:
        raise ValueError(
            f"flow_cells must be (2, H, W) = (2, {spec.size}, {spec.size}), got {flow.shape}"
        )
    if w.shape != spec.shape:
        raise ValueError(f"weights must be (H, W) = {spec.shape}, got {w.shape}")
    if not isinstance(depth, (int, np.integer)) or depth < 1:
        raise ValueError(f"depth must be an int >= 1, got {depth!r}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("weights must be finite and >= 0")
    w = np.where(np.isfinite(flow).all(0), w, 0.0)  # a cell without a flow carries no weight
    if not (w > 0).any():
        raise DegenerateInputError(
            "extraction: no cell has a positive weight (empty grid, or no flow anywhere)"
        )
    return np.nan_to_num(flow), w


def _cells(flow: np.ndarray, w: np.ndarray, spec: GridSpec) -> CellSet:
    flat = np.flatnonzero(w.ravel() > 0)
    row, col = np.divmod(flat, spec.size)
    colrow = np.stack([col, row], axis=1).astype(np.float64)
    p1 = spec.colrow_to_xy(colrow)
    flow_m = flow_cells_to_metres(flow, spec.cell_m).reshape(2, -1)[:, flat].T  # dx, dy
    return CellSet(flat, colrow, p1, p1 + flow_m, w.ravel()[flat])


def _components(pool: np.ndarray, shape: tuple[int, int], gap: int) -> tuple[np.ndarray, int]:
    """(H, W) int component label of each pool cell (0 elsewhere) and the count."""
    mask = pool.reshape(shape)
    radius = (gap + 1) // 2
    grown = ndimage.binary_dilation(mask, _EIGHT, iterations=radius) if radius else mask
    labels, n = ndimage.label(grown, structure=_EIGHT)
    return np.where(mask, labels, 0), n


def _level(index, fit, cells: CellSet, shape, n_candidate, members=None) -> ExtractionLevel:
    """The level of ``fit`` on ``cells``: its mask holds ``members`` (default: the inliers)."""
    members = fit.inliers if members is None else members
    mask = np.zeros(shape[0] * shape[1], bool)
    mask[cells.flat[members]] = True
    return ExtractionLevel(
        index=index,
        R=fit.R,
        t_m=fit.t_m,
        mask=mask.reshape(shape),
        n_cells=int(members.sum()),
        n_inliers=int(fit.inliers.sum()),
        mean_residual_cells=float(fit.residual_cells[members].mean()),
        n_candidate_cells=n_candidate,
    )


def _blends(fit, comp: CellSet, levels: list[ExtractionLevel], thr_m: float) -> np.ndarray:
    """(N,) bool: cells of ``comp`` whose flow is a blend of ``fit``'s motion and the
    closest earlier level's, nearer to ``fit``'s (module docstring, "blended cells").

    A cell holding a fraction a of points moving with motion k and 1 - a moving with j
    shows the mean flow a f_k + (1 - a) f_j: it lies on the segment between the two
    motions' flows, |r_k| + |r_j| = |f_k - f_j|, and nearer to f_k when a > 1/2 (the
    ground truth's majority vote). Noise lies off the segment.
    """
    r_k = residual_m(fit.R, fit.t_m, comp)
    f_k = comp.p1_m @ fit.R.T + fit.t_m
    r_prev = np.stack([residual_m(lv.R, lv.t_m, comp) for lv in levels])
    j = np.argmin(r_prev, axis=0)
    r_j = r_prev[j, np.arange(len(comp))]
    f_j = (
        np.einsum("nij,nj->ni", np.stack([lv.R for lv in levels])[j], comp.p1_m)
        + np.stack([lv.t_m for lv in levels])[j]
    )
    gap = np.linalg.norm(f_k - f_j, axis=1)
    return (r_k < r_j) & (r_k + r_j < gap + thr_m)


def extract_motions(
    flow_cells: np.ndarray,
    weights: np.ndarray,
    spec: GridSpec,
    *,
    depth: int,
    config: ExtractConfig = ExtractConfig(),
) -> Extraction:
    """Up to ``depth`` rigid motions of a flow field, level 0 the ego motion.

    Args:
        flow_cells: (2, H, W) flow_2_from_1 in cells of ``spec`` (channel 0 = d_col,
            1 = d_row), sampled at frame-1 cells; non-finite cells get no weight.
        weights: (H, W) >= 0 per-cell weights (occupancy of frame 1, or the ground
            truth's valid mask); only cells with a positive weight are explained.
        spec: the grid geometry (cell size, metric frame).
        depth: number of levels wanted, >= 1 (1 = the ego motion only).
        config: thresholds and hypotheses (:class:`ExtractConfig`).

    Returns:
        An :class:`Extraction`: a sequence of :class:`ExtractionLevel` (motions in frame 1's
        lidar frame, see the module docstring) with the reason of an early stop.

    Raises:
        ValueError: shapes or depth wrong, weights negative or non-finite.
        DegenerateInputError: no cell has a positive weight (nothing to fit).
    """
    flow, w = _check_inputs(flow_cells, weights, spec, depth)
    shape = spec.shape
    cells = _cells(flow, w, spec)
    thr_m = config.threshold_m(spec.cell_m)
    fit_opts = dict(
        threshold_m=thr_m,
        cell_m=spec.cell_m,
        min_cells=config.min_cells,
        refine_iters=config.refine_iters,
        ransac_samples=config.ransac_samples,
        rng=np.random.default_rng(config.seed),
    )
    seed = seed_from_flow(flow, w, spec, reweight_iters=config.reweight_iters)
    sigma_cells = None
    if config.threshold_mode == "mad" and seed is not None:
        # the threshold from the flow's own residual spread: the seed's residuals give a
        # first sigma, the robust fit at that threshold a better one (adaptive.py)
        thr_m, sigma_cells = _adaptive(seed, cells, spec, config)
        fit_opts["threshold_m"] = thr_m
        first = robust_fit(cells, seeds=[seed], tile_cells=config.tile_cells_ego, **fit_opts)
        if first is not None and first.inliers.any():
            thr_m, sigma_cells = _adaptive((first.R, first.t_m), cells, spec, config)
            fit_opts["threshold_m"] = thr_m
            seed = (first.R, first.t_m)
    ego = robust_fit(
        cells, seeds=[seed] if seed else [], tile_cells=config.tile_cells_ego, **fit_opts
    )
    if ego is None or not ego.inliers.any():
        raise DegenerateInputError(
            f"extraction: no rigid motion fits the {len(cells)} weighted cell(s)"
        )
    levels = [_level(0, ego, cells, shape, len(cells))]
    pool = np.zeros(shape[0] * shape[1], bool)
    pool[cells.flat[~ego.inliers]] = True
    stop_reason = None
    if config.scheme == "multi":
        from flowcore.extract.multimodel import multi_model_levels

        levels, stop_reason = multi_model_levels(
            levels, pool, cells, flow, w, spec, config, depth, fit_opts
        )
        depth_loop = 0
    else:
        depth_loop = depth
    while len(levels) < depth_loop:
        n_pool = int(pool.sum())
        if n_pool < config.min_cells:
            stop_reason = (
                f"stopped after {len(levels)} of {depth} levels: {n_pool} outlier cell(s) "
                f"remain, fewer than min_cells={config.min_cells}"
            )
            break
        found = _next_level(levels, pool, cells, flow, w, spec, config, fit_opts)
        if found is None:
            stop_reason = (
                f"stopped after {len(levels)} of {depth} levels: no connected set of the "
                f"{n_pool} remaining outlier cells has a rigid motion with >= "
                f"{config.min_cells} inliers"
            )
            break
        level, explained = found
        levels.append(level)
        pool[explained] = False
    return Extraction(
        levels=tuple(levels),
        depth=int(depth),
        stop_reason=stop_reason,
        n_weighted_cells=len(cells),
        # level masks are disjoint: each takes its cells out of the pool
        n_unexplained_cells=len(cells) - sum(lv.n_cells for lv in levels),
        shape=shape,
        weighted=w > 0,
        config=config,
        threshold_cells=fit_opts["threshold_m"] / spec.cell_m,
        sigma_cells=sigma_cells,
    )


def _adaptive(motion, cells: CellSet, spec: GridSpec, config: ExtractConfig):
    """(threshold in metres, sigma in cells) from the residual vectors of ``motion``
    (R, t) over ``cells`` (flowcore.extract.adaptive)."""
    R, t = motion
    e_cells = (cells.p1_m @ R.T + t - cells.p2_m) / spec.cell_m
    sigma = robust_sigma(e_cells)
    unit_cells = config.unit_m(spec.cell_m) / spec.cell_m  # cells per threshold unit
    thr_cells = (
        adaptive_threshold(
            sigma / unit_cells,
            k=config.mad_k,
            floor=config.inlier_threshold,
            ceil=config.threshold_ceil,
        )
        * unit_cells
    )
    return thr_cells * spec.cell_m, sigma


def _is_mover(fit, comp: CellSet, members: np.ndarray, ego: ExtractionLevel, thr_m: float) -> bool:
    """Whether the level's motion moves its member cells, on average, by more than
    ``thr_m`` (the threshold times ``mover_margin``) away from where the ego motion puts
    them (else an ego-like fragment of badly estimated static flow)."""
    p = comp.p1_m[members]
    d = (p @ fit.R.T + fit.t_m) - (p @ ego.R.T + ego.t_m)
    return bool(np.linalg.norm(d, axis=1).mean() > thr_m)


def coherent_members(
    members: np.ndarray, comp: CellSet, available: np.ndarray, spec: GridSpec, config
) -> np.ndarray:
    """(N,) bool over ``comp``: :func:`coherent_mask` of the member cells, holes filled
    with ``available`` cells of ``comp`` ((N,) bool)."""
    n = spec.shape[0] * spec.shape[1]
    m = np.zeros(n, bool)
    m[comp.flat[members]] = True
    cand = np.zeros(n, bool)
    cand[comp.flat[available]] = True
    out = coherent_mask(
        m.reshape(spec.shape),
        cand.reshape(spec.shape),
        min_cells=config.min_cells,
        merge_gap=config.merge_gap_cells,
    )
    return out.ravel()[comp.flat]


def _next_level(levels, pool, cells: CellSet, flow, w, spec, config: ExtractConfig, fit_opts):
    """The next level from the largest usable component of ``pool``, or None.

    Components that yield no level are dropped from ``pool`` (in place) so that the
    recursion never tries them again.
    """
    labels, n = _components(pool, spec.shape, config.merge_gap_cells)
    if n == 0:
        return None
    flat_labels = labels.ravel()
    sizes = np.bincount(flat_labels, weights=w.ravel() * pool, minlength=n + 1)
    sizes[0] = 0
    in_set = np.zeros(len(pool), bool)
    for lab in np.argsort(-sizes, kind="stable"):
        if sizes[lab] <= 0:
            break
        member = flat_labels == lab
        if member.sum() < config.min_cells:
            pool[member] = False  # too small ever to become a level
            continue
        in_set[:] = member
        comp = cells.select(in_set[cells.flat])
        seed = seed_from_flow(
            flow, member.reshape(spec.shape) * w, spec, reweight_iters=config.reweight_iters
        )
        fit = robust_fit(
            comp, seeds=[seed] if seed else [], tile_cells=config.tile_cells_object, **fit_opts
        )
        if fit is None or fit.inliers.sum() < config.min_cells:
            pool[member] = False
            continue
        members = fit.inliers
        if config.assign_blends:
            members = members | _blends(fit, comp, levels, fit_opts["threshold_m"])
        if config.coherence:
            members = coherent_members(members, comp, np.ones(len(comp), bool), spec, config)
            if members.sum() < config.min_cells or not _is_mover(
                fit, comp, members, levels[0], fit_opts["threshold_m"] * config.mover_margin
            ):
                pool[member] = False
                continue
        level = _level(len(levels), fit, comp, spec.shape, len(comp), members)
        return level, comp.flat[members]
    return None
