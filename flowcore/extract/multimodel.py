"""A multi-model alternative to the sequential recursion (``ExtractConfig(scheme="multi")``).

Sequential RANSAC (flowcore.extract.recursive) fits one connected outlier component after
another; the multi-model fits of the literature (J-linkage, Toldo & Fusiello 2008;
Progressive-X, Barath & Matas 2019) instead explain all outliers of level 0 by a set of
motions chosen together. This is a Progressive-X-like scheme on the grid:

1. hypothesis pool: for every connected component of the ego outliers (gaps of
   ``merge_gap_cells`` closed) with >= ``min_cells`` cells, the soft-reweighted seed, the
   component's plain fit, one fit per ``tile_cells_object`` tile and
   ``ransac_samples`` two-cell samples drawn inside the component (local sampling, as
   Progressive-X's neighbourhood sampler);
2. greedy selection (the "proposal" step): the hypothesis with the largest weighted
   support among the not yet explained outliers, refitted on that support until it is
   stable, becomes a motion, its support leaves the unexplained set; again while a
   hypothesis keeps >= ``min_cells`` supporting cells and fewer than ``depth`` levels exist;
3. labelling (the "optimisation" step): every outlier cell goes to the selected motion
   of least residual among those below the threshold (PEARL-style reassignment without
   the smoothness term), blends are added as in the sequential scheme, and with
   ``coherence`` each motion keeps only its spatially coherent parts
   (flowcore.extract.adaptive.coherent_mask).

The order of the levels is the order of selection (largest support first).
"""

from __future__ import annotations

import numpy as np

from flowcore.extract.fit import (
    CellSet,
    RobustFit,
    _scores,
    _try_fit,
    residual_m,
    seed_from_flow,
    tile_hypotheses,
)


def _local_samples(comp: CellSet, n: int, rng: np.random.Generator):
    from flowcore.extract.fit import sample_hypotheses

    return sample_hypotheses(comp, n, rng)


def _pool_hypotheses(pool_cells: CellSet, labels_flat, flow, w, spec, config, rng):
    hyps = []
    labs = labels_flat[pool_cells.flat]
    for lab in np.unique(labs[labs > 0]):
        sel = labs == lab
        if sel.sum() < config.min_cells:
            continue
        comp = pool_cells.select(sel)
        member = np.zeros(spec.shape[0] * spec.shape[1], bool)
        member[comp.flat] = True
        seed = seed_from_flow(
            flow, member.reshape(spec.shape) * w, spec, reweight_iters=config.reweight_iters
        )
        if seed is not None:
            hyps.append(seed)
        whole = _try_fit(comp, np.ones(len(comp), bool))
        if whole is not None:
            hyps.append(whole)
        hyps += tile_hypotheses(
            comp, tile_cells=config.tile_cells_object, min_cells=config.min_cells
        )
        hyps += _local_samples(comp, config.ransac_samples, rng)
    return hyps


def _refine(R, t, cells: CellSet, free: np.ndarray, thr_m: float, iters: int):
    inl = free & (residual_m(R, t, cells) < thr_m)
    for _ in range(iters):
        fit = _try_fit(cells, inl)
        if fit is None:
            break
        R, t = fit
        new = free & (residual_m(R, t, cells) < thr_m)
        if np.array_equal(new, inl):
            break
        inl = new
    return R, t, inl


def multi_model_levels(levels, pool, cells: CellSet, flow, w, spec, config, depth, fit_opts):
    """Levels 1.. of the multi-model scheme (module docstring) after level 0 in
    ``levels``; ``pool`` (H*W,) bool the ego outliers. Returns (levels, stop_reason)."""
    from flowcore.extract.recursive import (
        _blends,
        _components,
        _is_mover,
        _level,
        coherent_members,
    )

    thr_m = fit_opts["threshold_m"]
    rng = np.random.default_rng(config.seed + 1)
    in_pool = pool[cells.flat]
    P = cells.select(in_pool)
    if len(P) < config.min_cells:
        return levels, (
            f"stopped after 1 of {depth} levels: {len(P)} outlier cell(s) remain, fewer "
            f"than min_cells={config.min_cells}"
        )
    labels, _ = _components(pool, spec.shape, config.merge_gap_cells)
    hyps = _pool_hypotheses(P, labels.ravel(), flow, w, spec, config, rng)
    free = np.ones(len(P), bool)
    chosen: list[tuple[np.ndarray, np.ndarray]] = []
    alive = np.ones(len(hyps), bool)
    while hyps and len(chosen) < depth - 1 and alive.any():
        sub = P.select(free)
        if len(sub) < config.min_cells:
            break
        scores = _scores(hyps, sub, thr_m) * alive
        best = int(np.argmax(scores))
        if scores[best] <= 0:
            break
        R, t, inl = _refine(*hyps[best], P, free, thr_m, config.refine_iters)
        alive[best] = False
        if inl.sum() < config.min_cells:
            continue
        if config.coherence and not _is_mover(
            RobustFit(R, t, inl, np.zeros(len(P))), P, inl, levels[0], thr_m * config.mover_margin
        ):
            continue  # an ego-like motion of badly estimated static cells: no proposal
        chosen.append((R, t))
        free &= ~inl
    if not chosen:
        return levels, (
            f"stopped after 1 of {depth} levels: no motion explains >= "
            f"{config.min_cells} of the {len(P)} outlier cells"
        )
    # labelling: nearest chosen motion below the threshold
    res = np.stack([residual_m(R, t, P) for R, t in chosen])  # (M, N)
    near = np.argmin(res, axis=0)
    ok = res[near, np.arange(len(P))] < thr_m
    taken = np.zeros(len(P), bool)
    for k, (R, t) in enumerate(chosen):
        members = ok & (near == k) & ~taken
        fit = RobustFit(R, t, members, res[k] / spec.cell_m)
        if config.assign_blends:
            members = members | (_blends(fit, P, levels, thr_m) & ~taken & ~ok)
        if config.coherence:
            members = coherent_members(members, P, ~taken, spec, config)
            if members.sum() < config.min_cells or not _is_mover(
                fit, P, members, levels[0], thr_m * config.mover_margin
            ):
                continue
        if members.sum() < config.min_cells:
            continue
        taken |= members
        levels.append(_level(len(levels), fit, P, spec.shape, len(P), members))
    stop = None
    if len(levels) < depth:
        stop = (
            f"stopped after {len(levels)} of {depth} levels: the multi-model fit found no "
            f"further motion with >= {config.min_cells} cells"
        )
    return levels, stop
