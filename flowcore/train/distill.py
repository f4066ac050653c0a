"""Transform-consistency distillation (not in the paper): teach a trained network the
motions its training pairs lack, from its own flow and a known transform.

Why: the shipped grid network follows motion along the rows only (twin driving is mostly
straight), so the yaw fitted to its flow is 0.14 x the true yaw, and it gives moving agents
the ego's flow (docs/results.md). Training from scratch with relative-motion augmentation
under the paper's objective learned rotation but lost the network's accuracy, and
finetuning under that objective did not learn it at all.

How (after ARFlow's transform consistency, Liu et al. 2020, with a frozen teacher): for a
pair (g1, g2) the TEACHER (a frozen checkpoint) gives f on the pair as it is. The STUDENT
sees (g1, g2'), where g2' is the second scan turned by a random yaw about the sensor and
moved by whole cells (exact, as the augmentation does it: :class:`PairSource`) and then has
up to ``patches`` random rectangles moved by their own whole-cell shifts (independent
"objects"). Its target is exact given f:

    x2  = x1 + f(x1)               where frame 1's content lies in g2
    x2' = M x2 (+ s_k if x2 in rectangle k)    and in g2'
    target(x1) = x2' - x1

on the frame-1 cells that are occupied, whose x2' lands inside the window, that are not
covered by a moved rectangle, and where the teacher's own flow explains the data (its
warped residual below ``residual_max``): cells the teacher gets wrong (moving agents given
ego flow) are left to the paper's objective, which the student keeps training on (g1, g2').
No ground truth enters anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from flowcore.losses.warp import backward_warp, sample_positions


@dataclass(frozen=True)
class MovedPatch:
    """A rectangle [row0, row1) x [col0, col1) of g2' (window cells) whose content was
    moved by (d_rows, d_cols) whole cells."""

    row0: int
    row1: int
    col0: int
    col1: int
    d_rows: int
    d_cols: int


def sample_patches(
    rng: np.random.Generator,
    occupancy: np.ndarray,
    *,
    count: int,
    rows: tuple[int, int],
    cols: tuple[int, int],
    max_shift_cells: int,
) -> list[MovedPatch]:
    """Up to ``count`` rectangles centred on random occupied cells of ``occupancy`` (H, W),
    of a random size in ``rows`` x ``cols`` (inclusive ranges, cells) and a random non-zero
    shift in [-max_shift_cells, max_shift_cells] per axis. Fewer where nothing is occupied.
    """
    occ_r, occ_c = np.nonzero(occupancy > 0)
    if count <= 0 or occ_r.size == 0 or max_shift_cells <= 0:
        return []
    h, w = occupancy.shape
    out = []
    for _ in range(count):
        k = int(rng.integers(occ_r.size))
        ph = int(rng.integers(rows[0], rows[1] + 1))
        pw = int(rng.integers(cols[0], cols[1] + 1))
        r0 = int(np.clip(occ_r[k] - ph // 2, 0, max(0, h - ph)))
        c0 = int(np.clip(occ_c[k] - pw // 2, 0, max(0, w - pw)))
        while True:
            dr, dc = (int(v) for v in rng.integers(-max_shift_cells, max_shift_cells + 1, size=2))
            if dr or dc:
                break
        out.append(MovedPatch(r0, min(h, r0 + ph), c0, min(w, c0 + pw), dr, dc))
    return out


def move_patches(layers: np.ndarray, patches: list[MovedPatch]) -> tuple[np.ndarray, np.ndarray]:
    """(C, H, W) layers with each patch's content moved (zero left behind, clipped to the
    window), applied in order; and the (H, W) bool mask of cells a moved patch covers
    (content of the unmoved scene hidden there)."""
    out = layers.copy()
    h, w = layers.shape[-2:]
    covered = np.zeros((h, w), dtype=bool)
    for p in patches:
        content = out[:, p.row0 : p.row1, p.col0 : p.col1].copy()
        out[:, p.row0 : p.row1, p.col0 : p.col1] = 0.0
        r0, c0 = p.row0 + p.d_rows, p.col0 + p.d_cols
        rr0, cc0 = max(0, r0), max(0, c0)
        rr1, cc1 = min(h, r0 + content.shape[1]), min(w, c0 + content.shape[2])
        if rr1 <= rr0 or cc1 <= cc0:
            continue
        out[:, rr0:rr1, cc0:cc1] = content[:, rr0 - r0 : rr1 - r0, cc0 - c0 : cc1 - c0]
        covered[rr0:rr1, cc0:cc1] = True
    return out, covered


def relative_transform_colrow(
    spec,
    yaw_rad: float,
    shift: tuple[int, int],
    relative_shift: tuple[int, int],
    origin: tuple[int, int],
) -> np.ndarray:
    """(2, 3) affine M on window (col, row) coordinates, from the second grid as it is to
    the student's: content at p of a grid moved by ``shift`` (rows, cols) lies at M p once
    its scan is also turned by ``yaw_rad`` about the sensor and its grid moved by
    ``relative_shift`` more (:func:`flowcore.train.augment.rotate_points`,
    :func:`~flowcore.train.augment.shift_grid`). ``origin`` (row, col): the window's
    top-left cell in the full grid."""
    o = np.array([origin[1], origin[0]], dtype=np.float64)
    s = np.array([shift[1], shift[0]], dtype=np.float64)
    basis = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])  # window (col, row)
    xy = spec.colrow_to_xy(basis + o - s)
    c, n = np.cos(yaw_rad), np.sin(yaw_rad)
    turned = np.stack([c * xy[:, 0] - n * xy[:, 1], n * xy[:, 0] + c * xy[:, 1]], axis=1)
    rel = np.array([relative_shift[1], relative_shift[0]], dtype=np.float64)
    moved = spec.xy_to_colrow(turned) + s + rel - o
    A = np.stack([moved[1] - moved[0], moved[2] - moved[0]], axis=1)  # images of e_col, e_row
    return np.concatenate([A, moved[0][:, None]], axis=1).astype(np.float32)


@dataclass
class DistillBatch:
    """One step's samples: the student's pair (g1, g2'), the pair as it is (g1, g2) for
    the teacher, the transform and the moved rectangles between g2 and g2'.

    g1, g2, g2_ref: (B, C, H, W); occ_1, occ_2: (B, 1, H, W); transform
    (B, 2, 3); covered (B, 1, H, W) bool; patches: B lists of :class:`MovedPatch`.
    """

    g1: torch.Tensor
    g2: torch.Tensor
    occ_1: torch.Tensor
    occ_2: torch.Tensor
    g2_ref: torch.Tensor
    transform: torch.Tensor
    covered: torch.Tensor
    patches: list[list[MovedPatch]]


def distill_batch(
    source, step: int, config, *, batch_size: int, rank: int = 0, world_size: int = 1, seed: int = 0
) -> DistillBatch:
    """The :class:`DistillBatch` of this step and rank from a
    :class:`flowcore.train.data.PairSource` (same pairs, augmentation and windows as its
    :meth:`~flowcore.train.data.PairSource.batch`) under ``config`` (a DistillConfig)."""
    samples, patch_lists = [], []
    for k in range(batch_size):
        pair, aug, origin = source.draw((step * world_size + rank) * batch_size + k, seed)
        x1, x2, o1, _, x2r, _ = source.sample(pair, aug, crop_origin=origin, with_reference=True)
        patches = sample_patches(
            np.random.default_rng([seed, step * world_size + rank, k, 2]),
            x2[0],
            count=config.patches,
            rows=config.patch_rows,
            cols=config.patch_cols,
            max_shift_cells=config.patch_shift_cells,
        )
        x2, covered = move_patches(x2, patches)
        M = relative_transform_colrow(
            source.spec,
            aug.relative_yaw_rad,
            (aug.shift_rows, aug.shift_cols),
            (aug.relative_shift_rows, aug.relative_shift_cols),
            origin or (0, 0),
        )
        o2 = (x2[:1] > 0).astype(np.float32)
        samples.append((x1, x2, o1, o2, x2r, M, covered[None]))
        patch_lists.append(patches)
    g1, g2, o1, o2, g2r, M, cov = (
        torch.from_numpy(np.stack(v)) for v in zip(*samples, strict=True)
    )
    return DistillBatch(g1, g2, o1, o2, g2r, M, cov, patch_lists)


def distill_target(
    teacher_flow: torch.Tensor,
    transform: torch.Tensor,
    patches: list[list[MovedPatch]],
) -> tuple[torch.Tensor, torch.Tensor]:
    """The student's target flow on (g1, g2') from the teacher's flow on (g1, g2).

    Args:
        teacher_flow: (B, 2, H, W) f_{2<-1} in window cells (channel 0 columns).
        transform: (B, 2, 3) M per sample (:func:`relative_transform_colrow`).
        patches: per sample, the rectangles moved in g2' (:func:`move_patches`).

    Returns:
        target (B, 2, H, W) f_{2'<-1} in cells, and moved (B, 1, H, W) bool: the cells
        whose content moved with a rectangle.
    """
    pos2 = sample_positions(teacher_flow)  # (B, 2, H, W): (col, row) in g2
    A, t = transform[:, :, :2], transform[:, :, 2]
    pos2p = torch.einsum("bij,bjhw->bihw", A, pos2) + t[:, :, None, None]
    moved = torch.zeros_like(pos2p[:, :1], dtype=torch.bool)
    for b, plist in enumerate(patches):
        # the rectangle the content was cut from, in g2 after M
        col = torch.floor(pos2p[b, 0] + 0.5)
        row = torch.floor(pos2p[b, 1] + 0.5)
        d_col = torch.zeros_like(col)
        d_row = torch.zeros_like(row)
        for p in plist:  # a later rectangle moves what an earlier one left there
            inside = (row >= p.row0) & (row < p.row1) & (col >= p.col0) & (col < p.col1)
            d_col = torch.where(inside, float(p.d_cols), d_col)
            d_row = torch.where(inside, float(p.d_rows), d_row)
            moved[b, 0] |= inside
        pos2p[b, 0] += d_col
        pos2p[b, 1] += d_row
    return pos2p - sample_positions(torch.zeros_like(teacher_flow)), moved


def distill_weight(
    target: torch.Tensor,
    moved: torch.Tensor,
    occupancy_1: torch.Tensor,
    covered: torch.Tensor,
    residual: torch.Tensor,
    residual_max: float,
) -> torch.Tensor:
    """(B, 1, H, W) in {0, 1}: the frame-1 cells with a valid target.

    Valid: occupied (``occupancy_1`` (B, 1, H, W) > 0), landing inside the window, not
    hidden (landing on a cell a moved rectangle covers, ``covered`` (B, 1, H, W) bool,
    without having moved with one, ``moved`` from :func:`distill_target`), and explained
    by the teacher (``residual`` (B, 1, H, W) of :func:`teacher_residual` below
    ``residual_max``).
    """
    b, _, h, w = target.shape
    pos = sample_positions(target.detach())
    inside = (pos[:, 0] >= 0) & (pos[:, 0] <= w - 1) & (pos[:, 1] >= 0) & (pos[:, 1] <= h - 1)
    col = torch.floor(pos[:, 0] + 0.5).clamp(0, w - 1).long()
    row = torch.floor(pos[:, 1] + 0.5).clamp(0, h - 1).long()
    lands_covered = torch.gather(covered.reshape(b, -1), 1, (row * w + col).reshape(b, -1))
    hidden = lands_covered.view(b, 1, h, w) & ~moved
    m = inside[:, None] & (occupancy_1 > 0) & (residual < residual_max) & ~hidden
    return m.to(target.dtype)


def teacher_residual(
    image_1: torch.Tensor, image_2: torch.Tensor, teacher_flow: torch.Tensor
) -> torch.Tensor:
    """(B, 1, H, W) mean absolute difference over the layers between frame 1 and frame 2
    warped by the teacher's flow: where it is large the teacher's flow does not explain
    the data (a moving agent given the ego's flow, say)."""
    warped = backward_warp(image_2, teacher_flow)
    return (image_1 - warped).abs().mean(dim=1, keepdim=True)
