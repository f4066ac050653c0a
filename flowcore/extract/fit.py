"""The robust rigid fit of one level: hypotheses, the best by inlier weight, hard refits.

The closed-form weighted least squares is the losses' own (:func:`fit_rigid_2d_numpy`,
Marx 2017 / Kabsch in 2D) and the soft reweighting seed is the motion term's ego-motion
estimate (:func:`flowcore.losses.estimate_motion`, weights m_motion = 1 - tanh(|r|^2) of
the previous fit). Neither is re-implemented here; this module only chooses between
hypotheses and trims to the inliers:

1. hypotheses: the seed, the plain weighted fit of the whole cell set, one local fit per
   square tile of the set (spatially coherent samples, so that one of them lies inside
   the dominant motion even when the plain fit is biased), and RANSAC's minimal samples
   (fits of two random cells, batched: exact where both cells hold one exact motion);
2. score = total weight of the cells whose residual is below the threshold; best wins;
3. refit on its inliers until the inlier set stops changing (at most ``refine_iters``).

Points are metric (x, y) in frame 1's lidar frame; the motion maps them to frame 2's:
p2 ~ R p1 + t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from flowcore.errors import DegenerateInputError
from flowcore.grid.spec import GridSpec
from flowcore.losses.egomotion import estimate_motion
from flowcore.losses.rigid import fit_rigid_2d, fit_rigid_2d_numpy


@dataclass(frozen=True, eq=False)
class CellSet:
    """Cells with a flow, as metric correspondences.

    Attributes:
        flat: (N,) int64 flat cell index (row * W + col).
        colrow: (N, 2) float64 integer (col, row) of the cells.
        p1_m: (N, 2) float64 cell centres x, y in frame 1's lidar frame, metres.
        p2_m: (N, 2) float64 p1 + flow in metres (where the cell's content is in frame 2).
        weight: (N,) float64 > 0.
    """

    flat: np.ndarray
    colrow: np.ndarray
    p1_m: np.ndarray
    p2_m: np.ndarray
    weight: np.ndarray

    def __len__(self) -> int:
        return len(self.flat)

    def select(self, keep: np.ndarray) -> CellSet:
        return CellSet(
            self.flat[keep], self.colrow[keep], self.p1_m[keep], self.p2_m[keep], self.weight[keep]
        )


@dataclass(frozen=True, eq=False)
class RobustFit:
    """R (2, 2), t_m (2,) with p2 ~ R p1 + t; ``inliers`` (N,) bool and ``residual_cells``
    (N,) residual norm in cells, both over the fitted :class:`CellSet`."""

    R: np.ndarray
    t_m: np.ndarray
    inliers: np.ndarray
    residual_cells: np.ndarray


def residual_m(R: np.ndarray, t_m: np.ndarray, cells: CellSet) -> np.ndarray:
    """(N,) |R p1 + t - p2| in metres."""
    return np.linalg.norm(cells.p1_m @ R.T + t_m - cells.p2_m, axis=1)


def seed_from_flow(
    flow_cells: np.ndarray, weights: np.ndarray, spec: GridSpec, *, reweight_iters: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`estimate_motion` on a (2, H, W) flow with (H, W) weights, in float64.

    Returns (R (2, 2), t (2,)) or None where the weights are all zero.
    """
    if not (weights > 0).any():
        return None
    flow = torch.from_numpy(np.ascontiguousarray(flow_cells, dtype=np.float64))[None]
    w = torch.from_numpy(np.ascontiguousarray(weights, dtype=np.float64))[None, None]
    R, t = estimate_motion(flow, w, spec, reweight_iters=reweight_iters)
    return R[0].numpy(), t[0].numpy()


def _try_fit(cells: CellSet, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    if keep.sum() < 3:
        return None
    try:
        return fit_rigid_2d_numpy(cells.p1_m[keep], cells.p2_m[keep], cells.weight[keep])
    except DegenerateInputError:
        return None


def tile_hypotheses(
    cells: CellSet, *, tile_cells: int, min_cells: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """One weighted fit per ``tile_cells``-square tile holding >= ``min_cells`` cells."""
    tile = np.floor(cells.colrow / tile_cells).astype(np.int64)
    key = tile[:, 1] * (1 << 20) + tile[:, 0]
    uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    out = []
    for k in np.flatnonzero(counts >= min_cells):
        fit = _try_fit(cells, inverse == k)
        if fit is not None:
            out.append(fit)
    return out


def sample_hypotheses(
    cells: CellSet, n_samples: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """RANSAC's minimal samples: ``n_samples`` rigid fits of two random distinct cells,
    in one batched :func:`fit_rigid_2d` call. Two cells that hold the exact motion of
    one object give exactly that motion, however many blended or noisy cells surround
    them (a least-squares fit of the whole set would be biased by those)."""
    n = len(cells)
    if n < 2 or n_samples < 1:
        return []
    i = rng.integers(0, n, n_samples)
    j = (i + rng.integers(1, n, n_samples)) % n  # j != i
    idx = np.stack([i, j], axis=1)
    p1 = torch.from_numpy(cells.p1_m[idx])
    p2 = torch.from_numpy(cells.p2_m[idx])
    R, t = fit_rigid_2d(p1, p2, torch.ones(idx.shape, dtype=torch.float64))
    return list(zip(R.numpy(), t.numpy(), strict=True))


def _scores(hyps, cells: CellSet, threshold_m: float, chunk: int = 32) -> np.ndarray:
    """(K,) total weight of the inliers of each hypothesis, K at a time in ``chunk``s."""
    out = []
    for k in range(0, len(hyps), chunk):
        R = np.stack([h[0] for h in hyps[k : k + chunk]])  # (k, 2, 2)
        t = np.stack([h[1] for h in hyps[k : k + chunk]])  # (k, 2)
        pred = np.einsum("kij,nj->kni", R, cells.p1_m) + t[:, None, :]
        res = np.linalg.norm(pred - cells.p2_m[None], axis=-1)  # (k, N)
        out.append(((res < threshold_m) * cells.weight).sum(axis=1))
    return np.concatenate(out)


def robust_fit(
    cells: CellSet,
    *,
    threshold_m: float,
    cell_m: float,
    seeds: list[tuple[np.ndarray, np.ndarray]],
    tile_cells: int,
    min_cells: int,
    refine_iters: int,
    ransac_samples: int = 0,
    rng: np.random.Generator | None = None,
) -> RobustFit | None:
    """The dominant rigid motion of ``cells`` (see the module docstring); None when no
    hypothesis can be formed (fewer than 3 cells, or all coincide)."""
    hyps = list(seeds)
    whole = _try_fit(cells, np.ones(len(cells), bool))
    if whole is not None:
        hyps.append(whole)
    hyps += tile_hypotheses(cells, tile_cells=tile_cells, min_cells=min_cells)
    if ransac_samples > 0:
        hyps += sample_hypotheses(cells, ransac_samples, rng or np.random.default_rng(0))
    if not hyps:
        return None
    # the first best wins a tie: seeds, then the whole set, tiles, samples
    R, t = hyps[int(np.argmax(_scores(hyps, cells, threshold_m)))]
    inl = residual_m(R, t, cells) < threshold_m
    for _ in range(refine_iters):
        fit = _try_fit(cells, inl)
        if fit is None:
            break
        R, t = fit
        new = residual_m(R, t, cells) < threshold_m
        if np.array_equal(new, inl):
            break
        inl = new
    res = residual_m(R, t, cells)
    return RobustFit(R, t, res < threshold_m, res / cell_m)
