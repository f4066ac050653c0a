"""Test-time refinement of the network's flow and ego motion (issue 16, ``docs/model.md``
"Refinement after the rigid fit").

**The ego motion** (:func:`refine_ego`): the network's rigid fit is the start of a direct
registration of the two max-height images on the cells the network calls static and tall
(at least 0.3 m high): Gauss-Newton over (yaw, x, y) on Gaussian-smoothed images, sigma 2,
1 then 0.5 cell, with Huber weights (0.05 m), chosen on twin 08 (``docs/model.md``). On
every 10th pair of twin 08's frames 0-200 it took the yaw's mean error from 0.068 to
0.013 deg and the translation's from 0.050 to 0.014 m (measured with Huber 0.1 m).

**The flow** (:func:`refine_objects`):

The network's flow is good on the static world and blurred on movers (its moving-cell EPE
on twin 08 is 1.5x the teacher's). After the rigid fit, the same rules that make the
teacher's labels (:func:`flowcore.teacher.flow.teacher_flow`, :data:`flowcore.teacher.SEARCH_LABELS`)
are run with the network's flow in the place of DIS:

- occupied cells the ego motion explains take the fitted ego flow exactly, and so do the
  ground's cells whose every reflection lies at or below the ground estimate (empty in the
  max-height image);
- the tall cells whose network flow leaves the ego flow by more than 1.5 cells (and that
  the ego motion leaves unexplained) are clustered; each cluster, grown by 3 cells and by
  the small object it lies on, gets the one translation that best explains its heights in
  the other grid (:func:`flowcore.teacher.register.register_cluster`), when that
  translation is clear (and not on the search window's edge: :data:`REFINE_LABELS`);
- every small tall object no mover holds (3-80 cells: cyclists, far cars, posts, whose
  few cells the clustering above never reaches) is registered on its own
  (:func:`refine_small_objects`), starting from the network's mean flow on it: it moves
  by the shift found when that shift is at least 2 cells and explains its heights much
  better than the ego motion, and takes the ego flow otherwise;
- every mover's shift is then refined below the cell (:func:`refine_mover_shifts`);
- every other cell (empty, doubted, an unclear cluster) keeps the network's flow.

**The ego motion, second pass** (:func:`refined_static_cells`): in ``ego_objects`` the
registration runs once more, at sigma 0.5 cell, on the tall cells the refinement left on
the ego flow (no mover, no doubted cell), and every flow moves with it.

**Walkers, from the scan before** (:func:`refine_walkers`), last: where the pipeline is given
the scan before frame 1 (``FlowPipeline.run(grid_0=...)``: the eval, the app and the
extraction give it wherever the sequence has one), each small object still on the ego flow
gets one constant velocity over the three scans (:func:`fit_walker`), taken when it is
clearly better than standing still and each scan alone agrees with it.

Nothing here is learned or reads ground truth; the network supplies the candidates and the
ego motion, the registration the movers' translations. Pure numpy, (H, W) grids.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from flowcore.grid.spec import GridSpec
from flowcore.teacher import SEARCH_LABELS, teacher_flow
from flowcore.teacher.register import register_cluster

# the modes of FlowPipeline.refine: "none"; "objects" (the flow only); "ego_objects" (the
# ego motion first, then the flow on the refined ego motion), what the shipped pipeline runs
REFINE_MODES = ("none", "objects", "ego_objects")
DEFAULT_REFINE = "ego_objects"
# the --refine option of flowviz eval and extract
REFINE_HELP = (
    "after the network's rigid fit: ego_objects (default: the ego motion registered, then "
    "the movers), objects (the movers only) or none (the network's flow and fit as they "
    "are; docs/model.md)"
)
# the cells the ego registration uses: at least this tall (the teacher's height cut) and
# within this many cells of the network's own ego flow
EGO_MIN_HEIGHT_M = 0.3
EGO_STATIC_RESIDUAL_CELLS = 1.5
# the second ego pass (refined_static_cells): its smoothing, and how close to the ego flow
# a refined cell must be to count as static
EGO_SECOND_PASS_SIGMAS_CELLS = (0.5,)
EGO_SECOND_PASS_RESIDUAL_CELLS = 0.5
# refine_small_objects, chosen on twin 08 and held to the real scans (docs/model.md):
# objects of this many tall cells, searched within this many cells of the network's mean
# flow on them; a shift is taken when it costs at most this share of the ego motion's cost,
# moves at least this far and explains at least this share of the object's cells
SMALL_OBJECT_CELLS = (3, 80)
SMALL_OBJECT_RADIUS_CELLS = 3
SMALL_OBJECT_MARGIN = 0.5
SMALL_OBJECT_MIN_SHIFT_CELLS = 2.0
SMALL_OBJECT_MIN_AGREE = 0.6
# refine_mover_shifts, chosen on twin 08 (docs/model.md): movers of at least this many tall
# cells, Gauss-Newton on images smoothed this much, a change of at most this many cells
MOVER_SUBCELL_MIN_CELLS = 8
MOVER_SUBCELL_SIGMA_CELLS = 0.5
MOVER_SUBCELL_ITERATIONS = 5
MOVER_SUBCELL_MAX_CHANGE_CELLS = 1.0
# refine_walkers, chosen on twin 08 and held to the real scans (docs/model.md,
# "Walkers from three scans"): a constant velocity per small object still on the ego flow,
# searched on this grid of velocities (cells per frame) over the scans before and after;
# taken when it is at least this fast, costs at most this share of standing still, and
# each scan alone finds a velocity within this many cells of it
WALKER_RADIUS_CELLS = 2.5
WALKER_STEP_CELLS = 0.25
WALKER_SIGMA_CELLS = 0.5
WALKER_MARGIN = 0.5
WALKER_MIN_SPEED_CELLS = 0.75
WALKER_MAX_DISAGREE_CELLS = 0.5


@dataclass(frozen=True)
class RefinedFlow:
    """flow: (2, H, W) float32 cells (d_col, d_row) at frame-1 cells; moving: (H, W) bool,
    the cells a registered mover holds; n_objects: movers registered."""

    flow: np.ndarray
    moving: np.ndarray
    n_objects: int


# the teacher's search labels with a best shift on the search window's edge called unclear
REFINE_LABELS = replace(SEARCH_LABELS, edge_unclear=True)


def check_refine_mode(mode: str) -> str:
    if mode not in REFINE_MODES:
        raise ValueError(f"refine {mode!r}: choose one of {', '.join(REFINE_MODES)}")
    return mode


def refine_objects(
    image_1_u8: np.ndarray,
    image_2_u8: np.ndarray,
    flow_fw_cells: np.ndarray,
    flow_bw_cells: np.ndarray,
    ego_flow_cells: np.ndarray,
    *,
    occupancy_1: np.ndarray | None = None,
    small_objects: bool = True,
) -> RefinedFlow:
    """The network's forward flow refined (module docstring).

    Args:
        image_1_u8, image_2_u8: (H, W) uint8 max-height images of both grids
            (:func:`flowcore.eval.baselines.layer_image_u8`), 0 = empty.
        flow_fw_cells: (2, H, W) the network's f_{2<-1} at frame-1 cells.
        flow_bw_cells: (2, H, W) its f_{1<-2} at frame-2 cells (read only by the teacher's
            "fb" evidence; the search labels use the warp evidence).
        ego_flow_cells: (2, H, W) the fitted rigid motion's flow at frame-1 cells.
        occupancy_1: (H, W) frame-1 occupancy (> 0: a reflection). Its cells that the image
            shows empty (every reflection at or below the ground estimate) are ground: they
            take the ego flow. None: the image's occupancy alone.
        small_objects: also register the small objects (:func:`refine_small_objects`).
    """
    fw = np.asarray(flow_fw_cells, dtype=np.float32)
    ego = np.asarray(ego_flow_cells, np.float32)
    lab = teacher_flow(
        image_1_u8, image_2_u8, ego, fw, np.asarray(flow_bw_cells, np.float32), REFINE_LABELS
    )
    decided = (lab.confidence > 0) | lab.moving
    if occupancy_1 is not None:
        decided |= (np.asarray(occupancy_1) > 0) & (np.asarray(image_1_u8) == 0) & ~lab.moving
    flow = np.where(decided[None], lab.flow, fw).astype(np.float32)
    if not small_objects:
        return RefinedFlow(flow, lab.moving, int(lab.n_movers))
    small = refine_small_objects(image_1_u8, image_2_u8, flow, lab.moving, ego, fw)
    flow = refine_mover_shifts(image_1_u8, image_2_u8, small.flow, small.moving, ego)
    return RefinedFlow(flow, small.moving, int(lab.n_movers) + small.n_objects)


def refine_mover_shifts(
    image_1_u8: np.ndarray,
    image_2_u8: np.ndarray,
    flow_cells: np.ndarray,
    moving: np.ndarray,
    ego_flow_cells: np.ndarray,
) -> np.ndarray:
    """(2, H, W) ``flow_cells`` with each mover's shift refined below the cell.

    The registration's shift is an integer search with a parabola through the costs of
    nearest-cell landings. Here each 8-connected set of ``moving`` cells with at least
    :data:`MOVER_SUBCELL_MIN_CELLS` tall cells gets Gauss-Newton steps on a translation,
    on the images smoothed at :data:`MOVER_SUBCELL_SIGMA_CELLS` (bilinear, Huber 0.05 m),
    from its tall cells' mean shift beyond ``ego_flow_cells``. The new shift is kept when
    it is within :data:`MOVER_SUBCELL_MAX_CHANGE_CELLS` of the start and lowers the mean
    absolute height difference there; all the set's cells move by the change.
    """
    from flowcore.eval.baselines import MAX_HEIGHT_RANGE_M

    flow = np.array(flow_cells, dtype=np.float32, copy=True)
    labels, n = ndimage.label(np.asarray(moving, bool), structure=np.ones((3, 3), bool))
    if n == 0:
        return flow
    cut_u8 = EGO_MIN_HEIGHT_M / MAX_HEIGHT_RANGE_M * 255.0
    huber_u8 = 0.05 / MAX_HEIGHT_RANGE_M * 255.0
    s1 = ndimage.gaussian_filter(np.asarray(image_1_u8, np.float64), MOVER_SUBCELL_SIGMA_CELLS)
    s2 = ndimage.gaussian_filter(np.asarray(image_2_u8, np.float64), MOVER_SUBCELL_SIGMA_CELLS)
    g_row, g_col = np.gradient(s2)
    tall = np.asarray(image_1_u8) > cut_u8

    def cost(rows, cols, at_rows, at_cols):
        at = np.stack([at_rows, at_cols])
        return float(np.abs(ndimage.map_coordinates(s2, at, order=1) - s1[rows, cols]).mean())

    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        members = labels[sl] == k
        rows, cols = np.nonzero(members & tall[sl])
        if len(rows) < MOVER_SUBCELL_MIN_CELLS:
            continue
        rows, cols = rows + sl[0].start, cols + sl[1].start
        ego = np.asarray(ego_flow_cells)[:, rows, cols].astype(np.float64)
        start = (flow[:, rows, cols] - ego).mean(axis=1).astype(np.float64)
        shift = start.copy()
        v1 = s1[rows, cols]
        for _ in range(MOVER_SUBCELL_ITERATIONS):
            at_r, at_c = rows + ego[1] + shift[1], cols + ego[0] + shift[0]
            at = np.stack([at_r, at_c])
            r = ndimage.map_coordinates(s2, at, order=1) - v1
            J = np.stack(
                [
                    ndimage.map_coordinates(g_col, at, order=1),
                    ndimage.map_coordinates(g_row, at, order=1),
                ],
                axis=-1,
            )
            w = np.minimum(1.0, huber_u8 / np.maximum(np.abs(r), 1e-9))
            Jw = J * w[:, None]
            step = -np.linalg.solve(Jw.T @ J + 1e-6 * np.eye(2), Jw.T @ r)
            if not np.all(np.isfinite(step)) or np.abs(step).max() > 2.0:
                shift = np.full(2, np.nan)  # ran off: keep the registration's shift
                break
            shift += step
            if np.abs(step).max() < 1e-3:
                break
        change = shift - start
        if not np.all(np.isfinite(change)) or np.hypot(*change) > MOVER_SUBCELL_MAX_CHANGE_CELLS:
            continue
        if cost(rows, cols, rows + ego[1] + shift[1], cols + ego[0] + shift[0]) >= cost(
            rows, cols, rows + ego[1] + start[1], cols + ego[0] + start[0]
        ):
            continue
        all_rows, all_cols = np.nonzero(members)
        flow[:, all_rows + sl[0].start, all_cols + sl[1].start] += change[:, None].astype(
            np.float32
        )
    return flow


def height_cost(image_1_u8, image_2_u8, rows, cols, flow_colrow, cap_u8: float = 85.0) -> float:
    """Mean capped |h_1(x) - h_2(x + f(x))| (u8 units, nearest landing cell, an empty or
    off-grid landing reads 0) over the cells (``rows``, ``cols``: (N,)) moved by
    ``flow_colrow`` (2, N) cells: the cost of :func:`flowcore.teacher.register.register_cluster`."""
    h, w = image_2_u8.shape
    pc = np.floor(cols + flow_colrow[0] + 0.5).astype(np.int64)
    pr = np.floor(rows + flow_colrow[1] + 0.5).astype(np.int64)
    ok = (pc >= 0) & (pc < w) & (pr >= 0) & (pr < h)
    h2 = np.zeros(len(rows), np.float32)
    h2[ok] = image_2_u8[pr[ok], pc[ok]]
    return float(np.minimum(np.abs(image_1_u8[rows, cols].astype(np.float32) - h2), cap_u8).mean())


def small_tall_objects(image_1_u8: np.ndarray, moving: np.ndarray):
    """The objects :func:`refine_small_objects` and :func:`refine_walkers` test: each
    8-connected set of tall cells (the teacher's 0.3 m) of :data:`SMALL_OBJECT_CELLS` size
    with no cell in ``moving``, as (rows (N,), cols (N,)) int64 arrays of its frame-1 cells."""
    from flowcore.eval.baselines import MAX_HEIGHT_RANGE_M

    cut_u8 = REFINE_LABELS.height_cut_m / MAX_HEIGHT_RANGE_M * 255.0
    labels, n = ndimage.label(np.asarray(image_1_u8) > cut_u8, structure=np.ones((3, 3), bool))
    if n == 0:
        return
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    lo, hi = SMALL_OBJECT_CELLS
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None or not lo <= sizes[k] <= hi:
            continue
        inside = labels[sl] == k
        if np.asarray(moving)[sl][inside].any():
            continue
        rows, cols = np.nonzero(inside)
        yield rows + sl[0].start, cols + sl[1].start


def refine_small_objects(
    image_1_u8: np.ndarray,
    image_2_u8: np.ndarray,
    flow_cells: np.ndarray,
    moving: np.ndarray,
    ego_flow_cells: np.ndarray,
    network_flow_cells: np.ndarray,
) -> RefinedFlow:
    """The small tall objects no mover holds, each registered on its own.

    An object is an 8-connected set of tall cells (at least the teacher's 0.3 m) of
    :data:`SMALL_OBJECT_CELLS` size with no cell in ``moving``. Its cells' shifts beyond the
    ego flow are searched within :data:`SMALL_OBJECT_RADIUS_CELLS` of the network's mean
    shift on it (:func:`flowcore.teacher.register.register_cluster`). It moves by the best
    shift when that is not ambiguous, costs at most :data:`SMALL_OBJECT_MARGIN` of the ego
    motion's cost, is at least :data:`SMALL_OBJECT_MIN_SHIFT_CELLS` long and leaves at
    least :data:`SMALL_OBJECT_MIN_AGREE` of the object's cells within the teacher's
    tolerance; otherwise its cells take the ego flow (the network's flow on a few cells is
    noise: on twin 08's pedestrians it points anywhere). The thresholds are strict because
    most small tall objects are still: on twin 08 about 100 per pair, 3 of them moving, and
    the slow real scans have about 130; looser ones invented 16-42 movers per real pair.

    Args:
        image_1_u8, image_2_u8: (H, W) uint8 max-height images, 0 = empty.
        flow_cells: (2, H, W) the flow so far; moving: (H, W) bool, the movers so far.
        ego_flow_cells, network_flow_cells: (2, H, W) the ego motion's and the network's flow.

    Returns:
        flow and movers with the small objects' cells set; n_objects: small movers found.
    """
    from flowcore.eval.baselines import MAX_HEIGHT_RANGE_M

    tol_u8 = REFINE_LABELS.warp_tol_m / MAX_HEIGHT_RANGE_M * 255.0
    objects = list(small_tall_objects(image_1_u8, moving))
    flow = np.array(flow_cells, dtype=np.float32, copy=True)
    moving = np.array(moving, dtype=bool, copy=True)
    n_objects = 0
    for rows, cols in objects:
        ego = ego_flow_cells[:, rows, cols]
        start = np.round((network_flow_cells[:, rows, cols] - ego).mean(axis=1))
        fit = register_cluster(
            image_1_u8, image_2_u8, rows, cols, ego + start[:, None],
            radius=SMALL_OBJECT_RADIUS_CELLS, tol_u8=tol_u8,
        )  # fmt: skip
        shift = (start + fit.shift).astype(np.float32)
        clear = not fit.ambiguous and fit.cost <= SMALL_OBJECT_MARGIN * height_cost(
            image_1_u8, image_2_u8, rows, cols, ego
        )
        clear &= fit.agree >= SMALL_OBJECT_MIN_AGREE
        if clear and np.hypot(*shift) >= SMALL_OBJECT_MIN_SHIFT_CELLS:
            flow[:, rows, cols] = ego + shift[:, None]
            moving[rows, cols] = True
            n_objects += 1
        else:
            flow[:, rows, cols] = ego
    return RefinedFlow(flow, moving, n_objects)


@dataclass(frozen=True)
class WalkerFit:
    """One small object's velocity over three scans (cells per frame, d_col / d_row,
    beyond the ego flow): ``velocity`` the joint best, ``forward`` / ``backward`` what the
    next / previous scan alone prefers; ``ratio`` the joint cost at ``velocity`` over the
    cost of standing still."""

    velocity: np.ndarray
    forward: np.ndarray
    backward: np.ndarray
    ratio: float

    @property
    def walks(self) -> bool:
        """Whether the fit is taken (:data:`WALKER_MARGIN`, :data:`WALKER_MIN_SPEED_CELLS`,
        :data:`WALKER_MAX_DISAGREE_CELLS`)."""
        return bool(
            self.ratio <= WALKER_MARGIN
            and np.hypot(*self.velocity) >= WALKER_MIN_SPEED_CELLS
            and np.hypot(*(self.forward - self.velocity)) <= WALKER_MAX_DISAGREE_CELLS
            and np.hypot(*(self.backward - self.velocity)) <= WALKER_MAX_DISAGREE_CELLS
        )


def walker_velocities(radius: float = WALKER_RADIUS_CELLS, step: float = WALKER_STEP_CELLS):
    """(K, 2) the velocities searched (cells per frame, d_col / d_row), (0, 0) among them."""
    g = step * np.arange(-round(radius / step), round(radius / step) + 1)
    return np.stack(np.meshgrid(g, g, indexing="xy"), -1).reshape(-1, 2)


def fit_walker(
    smooth_0: np.ndarray,
    smooth_1: np.ndarray,
    smooth_2: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    ego_fw_colrow: np.ndarray,
    ego_bw_colrow: np.ndarray,
    *,
    cap_u8: float = 85.0,
) -> WalkerFit:
    """The constant velocity v that best explains an object's frame-1 heights in both other
    scans: frame 2 at x + ego_fw(x) + v and frame 0 at x + ego_bw(x) - v.

    Args:
        smooth_0, smooth_1, smooth_2: (H, W) float max-height images (u8 units) of the
            scans before, at and after frame 1, smoothed (:data:`WALKER_SIGMA_CELLS`).
        rows, cols: (N,) the object's frame-1 cells.
        ego_fw_colrow, ego_bw_colrow: (2, N) the ego flows to frame 2 and to frame 0 there.
    """
    V = walker_velocities()
    v1 = smooth_1[rows, cols][None]

    def cost(image, ego, sign):  # (K,) mean capped |h_1 - h_other| bilinear, 0 off the grid
        at_r = rows[None] + ego[1][None] + sign * V[:, 1:2]
        at_c = cols[None] + ego[0][None] + sign * V[:, 0:1]
        at = np.stack([at_r.ravel(), at_c.ravel()])
        h = ndimage.map_coordinates(image, at, order=1, cval=0.0).reshape(at_r.shape)
        return np.minimum(np.abs(h - v1), cap_u8).mean(axis=1)

    c_fw, c_bw = cost(smooth_2, ego_fw_colrow, 1.0), cost(smooth_0, ego_bw_colrow, -1.0)
    joint = c_fw + c_bw
    still = int(np.argmin(np.abs(V).sum(axis=1)))
    best = int(np.argmin(joint))
    return WalkerFit(
        velocity=V[best].astype(np.float32),
        forward=V[int(np.argmin(c_fw))].astype(np.float32),
        backward=V[int(np.argmin(c_bw))].astype(np.float32),
        ratio=float(joint[best] / max(joint[still], 1e-9)),
    )


def smoothed_for_walkers(*images_u8: np.ndarray) -> tuple[np.ndarray, ...]:
    """The (H, W) uint8 images as float64, smoothed at :data:`WALKER_SIGMA_CELLS`."""
    return tuple(
        ndimage.gaussian_filter(np.asarray(i, np.float64), WALKER_SIGMA_CELLS) for i in images_u8
    )


def ego_flow_before(
    max_height_1_m: np.ndarray,
    max_height_0_m: np.ndarray,
    occupancy_1: np.ndarray,
    refined: RefinedFlow,
    ego_fw_cells: np.ndarray,
    T_2_from_1: np.ndarray,
    spec: GridSpec,
) -> np.ndarray:
    """(2, H, W) float32 the ego flow f_{0<-1} to the scan before, at frame-1 cells: the
    two max-height images registered (:func:`refine_ego`) on the cells the refinement left
    static (:func:`refined_static_cells`), from the constant-velocity start
    inverse(``T_2_from_1``)."""
    from flowcore.grid.gt import ego_flow_cells

    static = refined_static_cells(max_height_1_m, occupancy_1, refined, ego_fw_cells)
    T_0_from_1 = refine_ego(
        max_height_1_m, max_height_0_m, static, np.linalg.inv(np.asarray(T_2_from_1)), spec
    )
    return ego_flow_cells(T_0_from_1, spec).astype(np.float32)


def refine_walkers(
    image_0_u8: np.ndarray,
    image_1_u8: np.ndarray,
    image_2_u8: np.ndarray,
    flow_cells: np.ndarray,
    moving: np.ndarray,
    ego_fw_cells: np.ndarray,
    ego_bw_cells: np.ndarray,
) -> RefinedFlow:
    """The small tall objects the two-scan refinement left on the ego flow, tested for a
    slow constant velocity over three scans (frame 0 before, frame 2 after frame 1).

    A walker moves about 0.8 cell per frame on the twin, below the 2 cells the two-scan
    rule (:func:`refine_small_objects`) needs to tell it from a still object's noise; over
    three scans it moves twice that, and a still object's noise does not repeat the same
    way in both. Each object of :func:`small_tall_objects` gets :func:`fit_walker`; where
    :attr:`WalkerFit.walks`, its cells take ``ego_fw + velocity`` and join the movers.

    Args:
        image_0_u8, image_1_u8, image_2_u8: (H, W) uint8 max-height images, 0 = empty.
        flow_cells: (2, H, W) the flow so far; moving: (H, W) bool, the movers so far.
        ego_fw_cells: (2, H, W) the ego flow f_{2<-1}; ego_bw_cells: (2, H, W) f_{0<-1}
            (:func:`ego_flow_before`), both at frame-1 cells.

    Returns:
        flow and movers with the walkers set; n_objects: walkers found.
    """
    flow = np.array(flow_cells, dtype=np.float32, copy=True)
    moving = np.array(moving, dtype=bool, copy=True)
    candidates = list(small_tall_objects(image_1_u8, moving))
    if not candidates:
        return RefinedFlow(flow, moving, 0)
    s0, s1, s2 = smoothed_for_walkers(image_0_u8, image_1_u8, image_2_u8)
    ego_fw, ego_bw = np.asarray(ego_fw_cells), np.asarray(ego_bw_cells)
    n_objects = 0
    for rows, cols in candidates:
        e_fw = ego_fw[:, rows, cols].astype(np.float64)
        e_bw = ego_bw[:, rows, cols].astype(np.float64)
        fit = fit_walker(s0, s1, s2, rows, cols, e_fw, e_bw)
        if fit.walks:
            flow[:, rows, cols] = (e_fw + fit.velocity[:, None]).astype(np.float32)
            moving[rows, cols] = True
            n_objects += 1
    return RefinedFlow(flow, moving, n_objects)


def refined_static_cells(
    max_height_1_m: np.ndarray,
    occupancy_1: np.ndarray,
    refined: RefinedFlow,
    ego_flow_cells: np.ndarray,
) -> np.ndarray:
    """(H, W) bool: the cells the second ego pass registers: occupied, at least
    :data:`EGO_MIN_HEIGHT_M` tall, held by no mover and refined to within
    :data:`EGO_SECOND_PASS_RESIDUAL_CELLS` of the ego flow."""
    residual = np.linalg.norm(np.asarray(refined.flow) - np.asarray(ego_flow_cells), axis=0)
    return (
        np.asarray(occupancy_1, bool)
        & (np.asarray(max_height_1_m) >= EGO_MIN_HEIGHT_M)
        & ~refined.moving
        & (residual < EGO_SECOND_PASS_RESIDUAL_CELLS)
    )


def ego_cells(
    max_height_1_m: np.ndarray,
    occupancy_1: np.ndarray,
    flow_fw_cells: np.ndarray,
    ego_flow_cells: np.ndarray,
) -> np.ndarray:
    """(H, W) bool: the cells :func:`refine_ego` registers: occupied, at least
    :data:`EGO_MIN_HEIGHT_M` tall, with a network flow within
    :data:`EGO_STATIC_RESIDUAL_CELLS` of the fitted ego flow."""
    residual = np.linalg.norm(np.asarray(flow_fw_cells) - np.asarray(ego_flow_cells), axis=0)
    return (
        np.asarray(occupancy_1, bool)
        & (np.asarray(max_height_1_m) >= EGO_MIN_HEIGHT_M)
        & (residual < EGO_STATIC_RESIDUAL_CELLS)
    )


def refine_ego(
    max_height_1_m: np.ndarray,
    max_height_2_m: np.ndarray,
    cells: np.ndarray,
    T_2_from_1: np.ndarray,
    spec: GridSpec,
    *,
    sigmas_cells: tuple[float, ...] = (2.0, 1.0, 0.5),
    iterations: int = 8,
    huber_m: float = 0.05,
    min_cells: int = 50,
    max_change_m: float = 0.5,
    max_change_deg: float = 2.0,
) -> np.ndarray:
    """The planar motion T_2_from_1 (4, 4) refined by registering the two (H, W)
    max-height images (metres) on ``cells`` ((H, W) bool, frame-1 cells), starting from
    ``T_2_from_1``: per smoothing level, Gauss-Newton steps minimising the Huber cost of
    h_2(R x + t) - h_1(x) over the cells' centres x (frame-1 lidar x-y, metres).

    Returns the start unchanged where fewer than ``min_cells`` cells are given, where a
    solve is singular or not finite, where the result moves more than ``max_change_m`` or
    ``max_change_deg`` from the start (a registration that ran off: a corridor leaves the
    motion along it unobserved), or where it does not lower the cost on the finest level.
    z, roll and pitch are zero, as in the rigid fit (:func:`flowcore.eval.trajectory.se2_to_se3`).
    """
    from flowcore.eval.trajectory import se2_to_se3

    T0 = np.asarray(T_2_from_1, dtype=np.float64)
    rows, cols = np.nonzero(cells)
    if len(rows) < min_cells:
        return T0
    h1 = np.asarray(max_height_1_m, np.float64)
    h2 = np.asarray(max_height_2_m, np.float64)
    P = spec.colrow_to_xy(np.stack([cols, rows], -1).astype(np.float64))
    yaw0, t0 = float(np.arctan2(T0[1, 0], T0[0, 0])), T0[:2, 3].astype(np.float64).copy()
    yaw, t = yaw0, t0.copy()

    def sample(img, yaw, t):
        c, s = np.cos(yaw), np.sin(yaw)
        cr = spec.xy_to_colrow(P @ np.array([[c, s], [-s, c]]) + t)
        at = np.stack([cr[:, 1], cr[:, 0]])
        return ndimage.map_coordinates(img, at, order=1, mode="constant", cval=0.0), at

    def huber_cost(r):
        a = np.abs(r)
        return float(np.where(a <= huber_m, 0.5 * a * a, huber_m * (a - 0.5 * huber_m)).sum())

    for sigma in sigmas_cells:
        i1, i2 = ndimage.gaussian_filter(h1, sigma), ndimage.gaussian_filter(h2, sigma)
        g_row, g_col = np.gradient(i2)
        v1 = i1[rows, cols]
        for _ in range(iterations):
            c, s = np.cos(yaw), np.sin(yaw)
            v2, at = sample(i2, yaw, t)
            # d col / d y = d row / d x = -1 / cell (flowcore.grid.spec)
            d_x = -ndimage.map_coordinates(g_row, at, order=1) / spec.cell_m
            d_y = -ndimage.map_coordinates(g_col, at, order=1) / spec.cell_m
            dq_dyaw = np.stack([-s * P[:, 0] - c * P[:, 1], c * P[:, 0] - s * P[:, 1]], -1)
            J = np.stack([d_x * dq_dyaw[:, 0] + d_y * dq_dyaw[:, 1], d_x, d_y], -1)
            r = v2 - v1
            w = np.minimum(1.0, huber_m / np.maximum(np.abs(r), 1e-12))
            Jw = J * w[:, None]
            try:
                step = -np.linalg.solve(Jw.T @ J + 1e-9 * np.eye(3), Jw.T @ r)
            except np.linalg.LinAlgError:
                return T0
            if not np.all(np.isfinite(step)):
                return T0
            yaw, t = yaw + float(step[0]), t + step[1:]
            if np.abs(step).max() < 1e-6:
                break
    if (
        np.linalg.norm(t - t0) > max_change_m
        or abs(np.degrees(yaw - yaw0)) > max_change_deg
        or huber_cost(sample(i2, yaw, t)[0] - v1) >= huber_cost(sample(i2, yaw0, t0)[0] - v1)
    ):
        return T0
    c, s = np.cos(yaw), np.sin(yaw)
    return se2_to_se3(np.array([[c, -s], [s, c]]), t)
