"""``flowviz bench extract``: recursive moving-object extraction measured over a sequence.

For each frame I of ``--frames A:B:STEP`` (B included; frame I is the pair (I-1, I), as
in ``flowviz extract`` and the app, so frame 0 has no pair and is skipped) and each flow
source, the flow of the pair is extracted (flowcore.extract on the grid, flowcore.camera
.extract on the image) and its levels k >= 1 are matched against the twin's ground-truth
movers:

- a **ground-truth mover** is an agent (instance id > 0) most of whose cells (pixels) move
  in the ground truth and that covers at least ``min_gt`` of them: valid cells of the
  rasterised ground truth (grid), pixels with a finite ground-truth flow (camera). The
  set is the same for every flow source.
- matching: IoU of every level k >= 1 with every agent (over the whole grid / image), and
  one-to-one greedy assignment by decreasing IoU among pairs with IoU >= 0.5.
- **recall** = matched movers / movers; **precision** = matched levels / levels, where a
  level matched (IoU >= 0.5) to an agent that is no counted mover (a mover smaller than
  ``min_gt``, or an agent that does not move) is left out of the count when the agent is
  a small mover and counted as false when it is static.
- the **ego IoU** is level 0's IoU with the static valid cells (pixels) that the
  extraction was asked to explain (flowcore.extract.evaluate, flowcore.camera.evaluate).
- the time per frame: the flow (both directions where the source gives two) and the
  extraction, separately, wall clock on this process's threads.

The flows and their confidence (flowcore.extract.adaptive, docs/extract.md):

- ``gt``: the twin's ground truth, weights its valid cells (pixels), no confidence needed;
- ``dis`` / ``farneback``: OpenCV flow both ways (grid: on the ``max_height`` layer, as
  the odometry baselines; camera: on the grey images), weights = forward-backward
  consistency (soft, :func:`consistency_weights`), on the obstacle cells for the grid
  (>= 0.3 m above ground: a height image has no texture on the ground);
- ``model``: the shipped network (grid: ``default.pt`` through FlowPipeline; camera:
  ``camera.pt``), both directions, weights = the network's own occlusion mask (the
  forward-backward test its loss uses) the same way, on the obstacle cells for the grid;
- ``teacher`` (grid only): the label-free teacher (:mod:`flowcore.teacher`), its ego motion
  from KISS-ICP on the pair's two scans alone, weights as for DIS.

The camera's adaptive settings (:data:`flowcore.camera.extract.ADAPTIVE_CAMERA`) carry
``use_scan_depth``: each pair's two lidar scans are projected into the images
(:func:`flowcore.camera.extract.pair_scan_depths`) for the depth test (docs/extract.md,
"The camera with the lidar's depth"); that projection is timed with the extraction.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from flowcore.errors import FlowvizError

GRID_SOURCES = ("gt", "dis", "farneback", "model", "teacher")
CAMERA_SOURCES = ("gt", "dis", "farneback", "model")
# the smallest ground-truth mover counted (state N): 20 cells of 0.15 m = 0.45 m^2 of
# occupied top view (a pedestrian covers 6-15, a car at 20-40 m 30-130 cells on twin 08);
# 100 pixels of the 621 x 188 images (a car at 40 m covers ~300)
MIN_GT_CELLS = 20
MIN_GT_PIXELS = 100
IOU_MATCH = 0.5


def parse_frames(text: str) -> list[int]:
    """ "A:B:STEP" -> [A, A + STEP, ..., <= B] (B included)."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise FlowvizError(f"--frames {text!r}: expected A:B or A:B:STEP")
    try:
        a, b = int(parts[0]), int(parts[1])
        step = int(parts[2]) if len(parts) == 3 else 1
    except ValueError:
        raise FlowvizError(f"--frames {text!r}: A, B and STEP must be integers") from None
    if a < 0 or b < a or step < 1:
        raise FlowvizError(f"--frames {text!r}: need 0 <= A <= B and STEP >= 1")
    return list(range(a, b + 1, step))


def match_movers(level_masks, inst: np.ndarray, movers: set[int], small: set[int]):
    """(n_matched, n_levels_counted, ious of matched pairs) of the levels' (H, W) bool
    masks against the agents of ``inst`` (H, W) int (-1 / 0: no agent): module docstring."""
    n_ids = int(max(inst.max(), 0)) + 1
    area = np.bincount(np.clip(inst, 0, None).ravel(), minlength=n_ids)
    pairs = []
    for li, m in enumerate(level_masks):
        inter = np.bincount(np.clip(inst[m], 0, None), minlength=n_ids)
        inter[0] = 0
        iou = inter / np.maximum(area + m.sum() - inter, 1)
        for k in np.flatnonzero(iou >= IOU_MATCH):
            pairs.append((float(iou[k]), li, int(k)))
    pairs.sort(reverse=True)
    used_l, used_k, matched, ignored = set(), set(), [], set()
    for iou, li, k in pairs:
        if li in used_l or k in used_k:
            continue
        used_l.add(li)
        used_k.add(k)
        if k in movers:
            matched.append(iou)
        elif k in small:
            ignored.add(li)
    return len(matched), len(level_masks) - len(ignored), matched


def _gt_movers(inst: np.ndarray, moving: np.ndarray, valid: np.ndarray, min_gt: int):
    ids = np.where(valid, inst, 0).astype(np.int64)
    n = int(max(ids.max(), 0)) + 1
    area = np.bincount(ids.ravel(), minlength=n)
    mov = np.bincount(ids[moving & valid], minlength=n)
    is_mover = (2 * mov > area) & (np.arange(n) > 0)
    big = {int(k) for k in np.flatnonzero(is_mover & (area >= min_gt))}
    small = {int(k) for k in np.flatnonzero(is_mover & (area < min_gt) & (area > 0))}
    return ids, big, small


# --- flows --------------------------------------------------------------------------


def _grid_flow(source, f1, f2, spec, pipeline, cells):
    import torch

    from flowcore.extract.adaptive import consistency_weights
    from flowcore.extract.flows import PairFlow, gt_pair_flow, obstacle_cells, occupancy
    from flowcore.grid import compute_grid, normalise_layers

    if source == "gt":
        return gt_pair_flow(f1, f2, spec)
    if source == "teacher":
        from flowcore.eval.baselines import layer_image_u8
        from flowcore.teacher import pair_teacher
        from flowcore.teacher.odometry import pair_motion

        g1 = compute_grid(f1.points_lidar, spec)
        g2 = compute_grid(f2.points_lidar, spec)
        T = pair_motion(f1.points_lidar, f2.points_lidar)
        tfw, tbw = pair_teacher(layer_image_u8(g1), layer_image_u8(g2), T, spec)
        fw, bw, occ = tfw.flow, tbw.flow, occupancy(g1)
    elif source == "model":
        g1, g2 = pipeline.grids(f1), pipeline.grids(f2)
        x1, occ1 = pipeline.tensors(g1)
        x2, _ = pipeline.tensors(g2)
        fw, bw = pipeline.infer(x1, x2)
        fw, bw, occ = fw[0].cpu().numpy(), bw[0].cpu().numpy(), occ1[0, 0].cpu().numpy()
    else:
        from flowcore.eval.baselines import dis_flow, farneback_flow
        from flowcore.pipeline import PairInputs

        g1 = compute_grid(f1.points_lidar, spec)
        g2 = compute_grid(f2.points_lidar, spec)
        x1 = torch.from_numpy(normalise_layers(g1))[None]
        x2 = torch.from_numpy(normalise_layers(g2))[None]
        fn = dis_flow if source == "dis" else farneback_flow
        fwt, bwt = fn(PairInputs(f1, f2, g1, g2, x1, x2, spec))
        fw, bw, occ = fwt[0].numpy(), bwt[0].numpy(), occupancy(g1)
    w = occ * consistency_weights(fw, bw)
    if cells == "obstacles":
        w = w * obstacle_cells(g1)
    return PairFlow(fw, w.astype(np.float32), source)


def _farneback_camera(image_1, image_2):
    import cv2

    from flowcore.camera.flows import consistent_pair_flow, to_grey

    g1, g2 = to_grey(image_1), to_grey(image_2)

    def one(a, b):
        f = cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 4, 15, 3, 5, 1.2, 0)
        return np.ascontiguousarray(f.transpose(2, 0, 1)).astype(np.float32)

    return consistent_pair_flow(one(g1, g2), one(g2, g1), "farneback")


def _camera_flow(source, seq, f1, f2, network):
    from flowcore.camera.flows import camera_pair_flow
    from flowcore.camera.pair import camera_gt_of

    gt = camera_gt_of(seq, f1.index)
    if source == "farneback":
        return _farneback_camera(f1.image_2, f2.image_2), gt
    img2 = f2.image_2 if source != "gt" else None
    flow = camera_pair_flow(
        source, f1.image_2, img2, gt, pair=(f1.index, f2.index), network=network
    )
    return flow, gt


# --- configs ------------------------------------------------------------------------


def grid_config(mode: str, scheme: str, min_cells: int | None = None):
    """The grid extraction's settings: "fixed" (the former constant 0.5-cell threshold,
    no coherence) or "adaptive" (flowcore.extract.config.ADAPTIVE); ``scheme``
    "sequential" or "multi"."""
    from flowcore.extract.config import ADAPTIVE, ExtractConfig

    base = ADAPTIVE if mode == "adaptive" else ExtractConfig()
    kw = {"scheme": scheme}
    if min_cells is not None:
        kw["min_cells"] = min_cells
    return replace(base, **kw)


def camera_config(mode: str, source: str, min_pixels: int | None = None):
    """The camera extraction's settings: "fixed" (the per-source pixel thresholds of
    ``flowviz extract``) or "adaptive" (MAD threshold, reference mask, coherence)."""
    from flowcore.camera.extract import (
        ADAPTIVE_CAMERA,
        DEFAULT_THRESHOLD_PX,
        CameraExtractConfig,
    )

    if mode == "adaptive":
        cfg = ADAPTIVE_CAMERA
    else:
        cfg = CameraExtractConfig(inlier_threshold_px=DEFAULT_THRESHOLD_PX.get(source, 1.0))
    if min_pixels is not None:
        cfg = replace(cfg, min_pixels=min_pixels)
    return cfg


# --- the benchmark --------------------------------------------------------------------


def run_extract_bench(
    seq_id: str,
    frames: list[int],
    *,
    modality: str,
    sources: list[str],
    data=None,
    depth: int = 6,
    mode: str = "adaptive",
    scheme: str = "sequential",
    min_gt: int | None = None,
    cells: str = "obstacles",
    extent_m: float = 60.0,
    cell_m: float = 0.15,
    log=None,
    camera_cfg=None,
) -> dict:
    """The benchmark's JSON (module docstring). ``cells`` is the grid cell selection of
    the estimated flows ("obstacles" or "occupied"); the gt flow always explains its
    valid cells. ``camera_cfg`` (a :class:`flowcore.camera.extract.CameraExtractConfig`)
    replaces the camera settings ``mode`` picks (the comparisons of docs/extract.md)."""
    from flowcore.bench.env import bench_environment
    from flowcore.sources import open_sequence

    if modality not in ("grid", "camera"):
        raise FlowvizError(f"--modality {modality!r}: grid or camera")
    allowed = GRID_SOURCES if modality == "grid" else CAMERA_SOURCES
    for s in sources:
        if s not in allowed:
            raise FlowvizError(f"--flow {s!r}: choose {', '.join(allowed)}")
    if depth < 2:
        raise FlowvizError(f"--depth {depth}: need >= 2 (the ego level and a mover)")
    seq = open_sequence(seq_id, data)
    pairs = [i for i in frames if 1 <= i < len(seq)]
    if not pairs:
        raise FlowvizError(f"no frame of {frames[:3]}... has a pair in a sequence of {len(seq)}")
    min_gt = (
        min_gt if min_gt is not None else (MIN_GT_CELLS if modality == "grid" else MIN_GT_PIXELS)
    )
    from flowcore.grid.spec import GridSpec

    try:
        spec = GridSpec(extent_m=extent_m, cell_m=cell_m)
    except ValueError as exc:
        raise FlowvizError(f"--extent/--cell: {exc}") from None
    rows = {}
    for source in sources:
        rows[source] = _bench_source(
            seq, pairs, source, modality, depth, mode, scheme, min_gt, cells, spec, log, camera_cfg
        )
    uses_net = "model" in sources
    out = {
        "benchmark": "extract",
        "sequence": seq_id,
        "source": "kitti" if data else "twin",
        "modality": modality,
        "frames": pairs,
        "n_pairs": len(pairs),
        "depth": depth,
        "mode": mode,
        "scheme": scheme,
        "cells": cells if modality == "grid" else None,
        "grid": {"extent_m": spec.extent_m, "cell_m": spec.cell_m} if modality == "grid" else None,
        "min_gt": min_gt,
        "min_gt_unit": "cells" if modality == "grid" else "pixels",
        "iou_match": IOU_MATCH,
        "recall_at_0.5": {s: r["recall_at_0.5"] for s, r in rows.items()},
        "precision_at_0.5": {s: r["precision_at_0.5"] for s, r in rows.items()},
        "rows": rows,
        "upper_bound": "gt" if "gt" in sources else None,
        **bench_environment(
            bf16=False, runtime="pytorch-eager" if uses_net else "none", precision="fp32"
        ),
    }
    return out


def _bench_source(
    seq, pairs, source, modality, depth, mode, scheme, min_gt, cells, spec, log, camera_cfg=None
):
    pipeline = network = None
    if source == "model":
        if modality == "grid":
            from flowcore.pipeline import FlowPipeline

            pipeline = FlowPipeline.from_checkpoint(None, spec=spec)
        else:
            from flowcore.camera.network import load_default_camera_network

            network = load_default_camera_network()
    n_movers = n_matched = n_levels = n_tp = 0
    ego_ious, t_flow, t_ext, thresholds, per_frame, ious = [], [], [], [], [], []
    for i in pairs:
        f1, f2 = seq.frame(i - 1), seq.frame(i)
        t0 = time.perf_counter()
        if modality == "grid":
            flow = _grid_flow(source, f1, f2, spec, pipeline, cells)
            t1 = time.perf_counter()
            rec = _grid_frame(flow, f1, f2, spec, depth, mode, scheme, min_gt, source)
        else:
            flow, gt = _camera_flow(source, seq, f1, f2, network)
            t1 = time.perf_counter()
            rec = _camera_frame(flow, f1, f2, gt, depth, mode, min_gt, source, camera_cfg)
        t2 = time.perf_counter()
        t_flow.append(t1 - t0)
        t_ext.append(t2 - t1)
        n_movers += rec["n_movers"]
        n_matched += rec["n_matched"]
        n_levels += rec["n_levels"]
        n_tp += rec["n_matched"]
        ious += rec.pop("ious")
        if rec["ego_iou"] is not None:
            ego_ious.append(rec["ego_iou"])
        if rec["threshold"] is not None:
            thresholds.append(rec["threshold"])
        per_frame.append({"frame": i, **rec})
        if log:
            log(f"{source} frame {i}: {rec}")
    return {
        "recall_at_0.5": n_matched / n_movers if n_movers else None,
        "precision_at_0.5": n_tp / n_levels if n_levels else None,
        "n_gt_movers": n_movers,
        "n_matched": n_matched,
        "n_levels_counted": n_levels,
        "mean_matched_iou": float(np.mean(ious)) if ious else None,
        "ego_iou_mean": float(np.mean(ego_ious)) if ego_ious else None,
        "threshold_median": float(np.median(thresholds)) if thresholds else None,
        "threshold_unit": "cells" if modality == "grid" else "px",
        "ms_per_frame_flow": 1e3 * float(np.mean(t_flow)),
        "ms_per_frame_extract": 1e3 * float(np.mean(t_ext)),
        "ms_per_frame": 1e3 * float(np.mean(np.add(t_flow, t_ext))),
        "per_frame": per_frame,
    }


def _grid_frame(flow, f1, f2, spec, depth, mode, scheme, min_gt, source):
    from flowcore.errors import DegenerateInputError
    from flowcore.extract import extract_motions
    from flowcore.grid.gt import rasterise_gt

    if f1.gt is None:
        raise FlowvizError(f"frame {f1.index} has no ground truth: bench extract needs the twin")
    gt = rasterise_gt(f1, f2, spec)
    valid = gt.valid > 0
    ids, movers, small = _gt_movers(gt.instance_id, gt.moving_mask <= 0.5, valid, min_gt)
    cfg = grid_config(mode, scheme)
    try:
        ex = extract_motions(flow.flow_cells, flow.weights, spec, depth=depth, config=cfg)
    except DegenerateInputError as exc:
        return _empty(len(movers), str(exc))
    static = valid & (gt.moving_mask > 0.5) & ex.weighted
    return _score(ex, static, ids, movers, small, ex.threshold_cells)


def _camera_frame(flow, f1, f2, gt, depth, mode, min_gt, source, cfg=None):
    from flowcore.camera.extract import extract_camera_motions
    from flowcore.camera.pair import camera_of
    from flowcore.errors import DegenerateInputError

    if gt is None:
        raise FlowvizError(f"frame {f1.index} has no camera ground truth: bench needs the twin")
    K, _ = camera_of(f1)
    valid = np.isfinite(np.asarray(gt.flow)).all(0)
    moving = gt.moving_mask == 0
    ids, movers, small = _gt_movers(gt.instance_id, moving, valid, min_gt)
    cfg = camera_config(mode, source) if cfg is None else cfg
    depths = {}
    if cfg.use_scan_depth:
        from flowcore.camera.extract import pair_scan_depths

        depths = pair_scan_depths(f1, f2, K, flow.flow.shape[1:])
    try:
        ex = extract_camera_motions(flow.flow, K, flow.weights, depth=depth, config=cfg, **depths)
    except DegenerateInputError as exc:
        return _empty(len(movers), str(exc))
    static = valid & ~moving & ex.weighted
    return _score(ex, static, ids, movers, small, ex.threshold_px)


def _score(ex, static, ids, movers, small, threshold) -> dict:
    """One frame's figures from an extraction ``ex`` (grid or camera): the ego level's IoU
    with the weighted static cells (pixels) ``static``, the movers matched at IoU >= 0.5."""
    ego = ex[0].mask
    ego_iou = float((ego & static).sum() / max((ego | static).sum(), 1))
    m, n_lv, ious = match_movers([lv.mask for lv in ex[1:]], ids, movers, small)
    return {
        "n_movers": len(movers),
        "n_matched": m,
        "n_levels": n_lv,
        "ego_iou": ego_iou,
        "threshold": threshold,
        "stop_reason": ex.stop_reason,
        "ious": ious,
    }


def _empty(n_movers: int, why: str) -> dict:
    return {
        "n_movers": n_movers,
        "n_matched": 0,
        "n_levels": 0,
        "ego_iou": None,
        "threshold": None,
        "stop_reason": why,
        "ious": [],
    }


__all__ = ["level_scores", "match_movers", "parse_frames", "run_extract_bench"]


def level_scores(ex, inst, moving, valid, *, min_gt: int) -> dict:
    """An extraction's levels against the ground truth, as this benchmark counts them, for
    one frame (the app's extraction panel): grid cells or image pixels alike.

    Args:
        ex: the levels (grid or camera extraction: ``ex[k].mask`` (H, W) bool, ``ex.weighted``).
        inst: (H, W) int agent id (0 static world, < 0 none); moving, valid: (H, W) bool.
        min_gt: the smallest mover counted (:data:`MIN_GT_CELLS`, :data:`MIN_GT_PIXELS`).

    Returns:
        ``levels``: per level ``iou`` and ``recall`` (the share of its target covered; level
        0's target is the weighted static cells, a moving level's the agent it overlaps
        best by IoU), ``target`` (0 static, agent id, None), ``matched`` (IoU >= 0.5 with a
        counted mover); the frame's ``n_movers``, ``n_matched`` and ``recall_at_0.5``
        (one-to-one matching, :func:`match_movers`), ``min_gt``.
    """
    ids, movers, small = _gt_movers(inst, moving, valid, min_gt)
    static = valid & ~moving & ex.weighted
    ego = ex[0].mask
    inter0 = int((ego & static).sum())
    levels = [
        {
            "level": 0,
            "target": 0,
            "iou": float(inter0 / max(int((ego | static).sum()), 1)),
            "recall": float(inter0 / max(int(static.sum()), 1)),
            "matched": None,
        }
    ]
    n_ids = int(max(ids.max(), 0)) + 1
    area = np.bincount(ids.ravel(), minlength=n_ids)
    for lv in list(ex)[1:]:
        inter = np.bincount(ids[lv.mask], minlength=n_ids)
        inter[0] = 0
        iou = inter / np.maximum(area + lv.mask.sum() - inter, 1)
        k = int(np.argmax(iou))
        hit = inter[k] > 0
        levels.append(
            {
                "level": int(lv.index),
                "target": k if hit else None,
                "iou": float(iou[k]) if hit else 0.0,
                "recall": float(inter[k] / max(area[k], 1)) if hit else 0.0,
                "matched": bool(hit and iou[k] >= IOU_MATCH and k in movers),
            }
        )
    n_matched, _, _ = match_movers([lv.mask for lv in list(ex)[1:]], ids, movers, small)
    return {
        "levels": levels,
        "n_movers": len(movers),
        "n_matched": n_matched,
        "recall_at_0.5": n_matched / len(movers) if movers else None,
        "min_gt": min_gt,
    }
