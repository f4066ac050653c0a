"""The label-free teacher's flow on one grid pair (issue 16; after ZeroFlow and ICP-Flow).

Given the ego motion of the pair (lidar odometry, :mod:`flowcore.teacher.odometry`) and the
two grids' max-height images, per direction:

1. **Static cells** get the exact ego flow ``ego`` (2, H, W) cells.
2. **Mover candidates**: occupied cells above ``height_cut_m`` where either
   - the classical flow (DIS, forward-backward consistent) departs from the ego flow by
     more than ``residual_cells``, or
   - the ego motion does not explain the occupancy: the cell lands on an empty part of the
     other grid (empty even after a 3 x 3 dilation).
3. **Clusters**: candidates dilated 3 x 3 (within the tall occupied cells), split into
   8-connected components of at least ``min_cluster_cells``. A cluster whose median DIS
   residual (over its consistent cells) is at least ``move_cells`` is a mover: all its
   cells take ego + that median (one rigid translation per object). Other clusters stay
   static.
4. **Confidence** per cell in [0, 1]: 1 on static cells that were no candidate; 0 on
   candidates the clustering rejected (too small, or no consistent DIS to move them by);
   on a mover, the share of its consistent cells whose DIS agrees with the cluster's flow
   within ``agree_cells``; 0 where the cell is empty.

Everything here is a pure function of numpy arrays. No ground truth is read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from flowcore.teacher.register import register_cluster


@dataclass(frozen=True)
class TeacherConfig:
    """Thresholds of :func:`teacher_flow` (cells of the grid; heights in metres)."""

    height_cut_m: float = 0.3
    residual_cells: float = 1.5
    min_cluster_cells: int = 8
    move_cells: float = 1.0
    agree_cells: float = 1.5
    unexplained: bool = True
    fb_alpha1: float = 0.01
    fb_alpha2: float = 0.5
    # which cells' classical flow counts as evidence: "warp" (it explains the heights
    # within warp_tol_m, better than the ego motion does) or "fb" (forward-backward
    # consistent; DIS's backward flow is often wrong on a car that moves with the ego)
    evidence: str = "warp"
    warp_tol_m: float = 0.15
    # a mover's flow: "median" (one translation for the cluster), "dis" (the classical
    # flow on its evidence cells, the median elsewhere in it) or "search" (the cluster
    # registered on its own, flowcore.teacher.register: one translation found by scoring
    # every shift within search_radius_cells; it moves when that explains the heights
    # better than the ego motion by search_margin, and is not ambiguous)
    mover_flow: str = "dis"
    search_radius_cells: int = 12
    search_margin: float = 0.8
    grow_cells: int = 1
    # a mover claims the small tall objects it touches (at most 3x its size, or 150 cells)
    claim_objects: bool = False
    # a tall cell where DIS departs from the ego motion by more than residual_cells, but
    # which no evidence test explained, is doubted (confidence 0) instead of labelled
    # static: measured on twin 08 (every 11th pair of 0-100), it takes 62 % of the wrong
    # "confident static" labels off moving cells for 1.3 % of the static ones
    doubt_tall_residual: bool = True
    # "search": a best shift on the search window's edge is unclear (the minimum may lie
    # outside it; on twin 09 frame 20 an agent standing still beside the ego was
    # "registered" 12 cells off this way). Off in the teacher's labels (t8 trained on
    # them), on in flowcore.refine
    edge_unclear: bool = False

    def __post_init__(self) -> None:
        for name in (
            "height_cut_m",
            "residual_cells",
            "move_cells",
            "agree_cells",
            "fb_alpha1",
            "fb_alpha2",
            "warp_tol_m",
            "search_margin",
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not np.isfinite(v)
                or v < 0
            ):
                raise ValueError(f"teacher.{name} must be a finite number >= 0, got {v!r}")
        for name in ("unexplained", "claim_objects", "doubt_tall_residual", "edge_unclear"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"teacher.{name} must be a bool, got {getattr(self, name)!r}")
        if self.mover_flow not in ("median", "dis", "search"):
            raise ValueError(
                f"teacher.mover_flow must be median, dis or search, got {self.mover_flow!r}"
            )
        r = self.search_radius_cells
        if isinstance(r, bool) or not isinstance(r, int) or not (1 <= r <= 40):
            raise ValueError(f"teacher.search_radius_cells must be an int in [1, 40], got {r!r}")
        if not (0.0 < self.search_margin <= 1.0):
            raise ValueError(f"teacher.search_margin must be in (0, 1], got {self.search_margin!r}")
        g = self.grow_cells
        if isinstance(g, bool) or not isinstance(g, int) or not (0 <= g <= 8):
            raise ValueError(f"teacher.grow_cells must be an int in [0, 8], got {g!r}")
        if self.evidence not in ("warp", "fb"):
            raise ValueError(f"teacher.evidence must be warp or fb, got {self.evidence!r}")
        m = self.min_cluster_cells
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ValueError(f"teacher.min_cluster_cells must be an int >= 1, got {m!r}")


@dataclass(frozen=True)
class TeacherLabels:
    """One direction's labels: ``flow`` (2, H, W) float32 cells at the first grid's cells,
    ``confidence`` (H, W) float32 in [0, 1], ``moving`` (H, W) bool (cells of movers),
    ``n_movers`` clusters called moving."""

    flow: np.ndarray
    confidence: np.ndarray
    moving: np.ndarray
    n_movers: int


def _sample_nearest(image: np.ndarray, pos_colrow: np.ndarray) -> np.ndarray:
    """(H, W) image read at (2, H, W) continuous (col, row) positions, nearest cell; 0
    outside."""
    h, w = image.shape
    col = np.floor(pos_colrow[0] + 0.5).astype(np.int64)
    row = np.floor(pos_colrow[1] + 0.5).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.zeros((h, w), dtype=image.dtype)
    out[inside] = image[row[inside], col[inside]]
    return out


def _grid_positions(h: int, w: int) -> np.ndarray:
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.stack([cols, rows])


def fb_consistent(
    flow_ab: np.ndarray, flow_ba: np.ndarray, *, alpha1: float = 0.01, alpha2: float = 0.5
) -> np.ndarray:
    """(H, W) bool: UnFlow's forward-backward test ``|f + b|^2 < alpha1 (|f|^2 + |b|^2) +
    alpha2`` of (2, H, W) flows (cells), with the backward flow read where the forward one
    lands, at the best of the 3 x 3 cells there (a sparse grid's landing cell is often
    empty, where a classical flow is interpolated)."""
    base = _grid_positions(*flow_ab.shape[-2:]) + flow_ab
    ok = np.zeros(flow_ab.shape[-2:], dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            pos = base + np.array([dc, dr], np.float32)[:, None, None]
            back = np.stack([_sample_nearest(flow_ba[k], pos) for k in range(2)])
            err = np.square(flow_ab + back).sum(0)
            mag = np.square(flow_ab).sum(0) + np.square(back).sum(0)
            ok |= err < alpha1 * mag + alpha2
    return ok


def warp_error(image_a: np.ndarray, image_b: np.ndarray, flow_ab: np.ndarray) -> np.ndarray:
    """(H, W) float32: how badly ``flow_ab`` (2, H, W) cells explains a's (H, W) uint8
    heights by b's, ``min |a(x) - b(x + f(x) + d)|`` over the 3 x 3 offsets d (u8 units;
    an empty landing cell reads 0, so an occupied cell landing on nothing scores its own
    height)."""
    base = _grid_positions(*image_a.shape) + flow_ab
    a = image_a.astype(np.float32)
    best = np.full(image_a.shape, np.inf, dtype=np.float32)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            pos = base + np.array([dc, dr], np.float32)[:, None, None]
            best = np.minimum(best, np.abs(a - _sample_nearest(image_b, pos).astype(np.float32)))
    return best


def _claim(labels, objects_lab, object_sizes, sl, inside, k: int, size: int):
    """Cluster ``k`` (``inside`` its cells within slice ``sl``) grown by the small tall
    objects it touches (at most 3x its size, or 150 cells): the (slice, mask) covering
    both. ``labels``: the clusters; ``objects_lab``: the tall objects, sizes
    ``object_sizes``."""
    touched = np.unique(objects_lab[sl][inside])
    touched = touched[touched > 0]
    small = touched[object_sizes[touched] <= max(3 * int(size), 150)]
    if not small.size:
        return sl, inside
    rr, cc = np.nonzero(np.isin(objects_lab, small))
    r0, r1 = min(sl[0].start, rr.min()), max(sl[0].stop, rr.max() + 1)
    c0, c1 = min(sl[1].start, cc.min()), max(sl[1].stop, cc.max() + 1)
    sl = (slice(r0, r1), slice(c0, c1))
    return sl, (labels[sl] == k) | np.isin(objects_lab[sl], small)


def teacher_flow(
    image_a: np.ndarray,
    image_b: np.ndarray,
    ego_ab: np.ndarray,
    dis_ab: np.ndarray,
    dis_ba: np.ndarray,
    config: TeacherConfig = TeacherConfig(),
) -> TeacherLabels:
    """The teacher's flow from grid a to grid b (module docstring).

    Args:
        image_a, image_b: (H, W) uint8 max-height images
            (:func:`flowcore.eval.baselines.layer_image_u8`); 0 = empty cell.
        ego_ab: (2, H, W) float cells, the ego motion's flow at a's cells.
        dis_ab, dis_ba: (2, H, W) float cells, the classical flow both ways (at a's and at
            b's cells).
        config: thresholds.
    """
    # the images' full scale (255 = this many metres); imported here, not at the top, so
    # that training configs (which hold a TeacherConfig) import this module cheaply
    from flowcore.eval.baselines import MAX_HEIGHT_RANGE_M

    occ_a, occ_b = image_a > 0, image_b > 0
    tol_u8 = config.warp_tol_m / MAX_HEIGHT_RANGE_M * 255.0
    cut_u8 = config.height_cut_m / MAX_HEIGHT_RANGE_M * 255.0
    tall = occ_a & (image_a > cut_u8)
    ego = ego_ab.astype(np.float32)
    residual = dis_ab.astype(np.float32) - ego
    r_norm = np.sqrt(np.square(residual).sum(0))
    if config.evidence == "fb":
        consistent = (
            fb_consistent(dis_ab, dis_ba, alpha1=config.fb_alpha1, alpha2=config.fb_alpha2) & occ_a
        )
    else:  # "warp": DIS explains the heights, and better than the ego motion does
        e_dis = warp_error(image_a, image_b, dis_ab)
        e_ego = warp_error(image_a, image_b, ego)
        tol = config.warp_tol_m / MAX_HEIGHT_RANGE_M * 255.0
        consistent = occ_a & (e_dis <= tol)
        consistent &= (r_norm <= config.residual_cells) | (e_dis + tol < e_ego)
    cand = tall & consistent & (r_norm > config.residual_cells)
    if config.unexplained:
        occ_b_wide = ndimage.binary_dilation(occ_b, structure=np.ones((3, 3), bool))
        lands = _sample_nearest(occ_b_wide.astype(np.uint8), _grid_positions(*occ_a.shape) + ego)
        cand |= tall & (lands == 0)
    k = 2 * config.grow_cells + 1
    grown = (
        ndimage.binary_dilation(cand, structure=np.ones((k, k), bool)) if k > 1 else cand
    ) & tall
    labels, n = ndimage.label(grown, structure=np.ones((3, 3), bool))
    # the tall objects: a mover claims the whole object it lies on when that object is
    # small (a car's uniform roof gives the classical flow no evidence of its own)
    objects_lab, _ = ndimage.label(tall, structure=np.ones((3, 3), bool))
    object_sizes = np.bincount(objects_lab.ravel())
    flow = ego.copy()
    conf = np.where(occ_a, 1.0, 0.0).astype(np.float32)
    conf[grown] = 0.0  # candidates stay uncertain unless a mover explains them
    if config.doubt_tall_residual:
        conf[tall & (r_norm > config.residual_cells)] = 0.0
    moving = np.zeros(occ_a.shape, dtype=bool)
    n_movers = 0
    if n:
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        objects = ndimage.find_objects(labels)
        for k, sl in enumerate(objects, start=1):
            if sl is None or sizes[k] < config.min_cluster_cells:
                continue
            inside = labels[sl] == k
            use = inside & consistent[sl]
            agree_search = None
            claimed = False
            if config.mover_flow == "search":
                if config.claim_objects:  # register the whole small object it lies on
                    sl, inside = _claim(labels, objects_lab, object_sizes, sl, inside, k, sizes[k])
                    claimed = True
                rr, cc = np.nonzero(inside)
                rr, cc = rr + sl[0].start, cc + sl[1].start
                fit = register_cluster(
                    image_a, image_b, rr, cc, ego[:, rr, cc],
                    radius=config.search_radius_cells, tol_u8=tol_u8,
                )  # fmt: skip
                med, agree_search = fit.shift, fit.agree
                unclear = fit.ambiguous or fit.cost > config.search_margin * fit.cost_ego
                if config.edge_unclear:
                    r = config.search_radius_cells
                    unclear |= bool(np.abs(np.round(fit.shift)).max() >= r)
                if unclear and np.hypot(*med) >= config.move_cells:
                    continue  # moved, but not clearly: no label
            else:
                if use.sum() < max(3, config.min_cluster_cells // 4):
                    continue
                med = np.median(residual[:, sl[0], sl[1]][:, use], axis=1)
            if np.hypot(*med) < config.move_cells:
                # a cluster that does not move is static after all
                conf[sl][inside & ~cand[sl]] = 1.0
                continue
            n_movers += 1
            if config.claim_objects and not claimed:
                sl, inside = _claim(labels, objects_lab, object_sizes, sl, inside, k, sizes[k])
                use = inside & consistent[sl]
            target = ego[:, sl[0], sl[1]] + med[:, None, None]
            if config.mover_flow == "dis":
                target = np.where(use, dis_ab[:, sl[0], sl[1]], target)
            flow[:, sl[0], sl[1]] = np.where(inside, target, flow[:, sl[0], sl[1]])
            if agree_search is not None:
                agree = agree_search
            else:
                err = np.sqrt(np.square(dis_ab[:, sl[0], sl[1]] - target).sum(0))
                agree = float((err[use] < config.agree_cells).mean())
            conf[sl][inside] = agree
            moving[sl][inside] = True
    return TeacherLabels(flow.astype(np.float32), conf, moving, n_movers)
