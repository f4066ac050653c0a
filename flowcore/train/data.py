"""Training pairs: (frame i, frame i+1) of the twin sequences, gridded and augmented.

With a proxy (:class:`flowcore.train.config.ProxyConfig`) a sample also carries the
classical flow of its window both ways and its weights (:meth:`PairSource.proxy_window`).

Which pairs a step sees is a function of (seed, step, rank) only: the global sample
position ``p = (step * world_size + rank) * batch_size + k`` indexes into epoch
``p // n``'s permutation of the ``n`` pairs (one permutation per epoch, seeded), so ranks
see disjoint shards of every epoch, and a resumed run sees exactly what an uninterrupted
one would.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence as Seq

import numpy as np
import torch

from flowcore.frame import Sequence
from flowcore.grid import GridConfig, compute_grid, normalise_layers
from flowcore.grid.spec import GridSpec
from flowcore.train.augment import PairAugmentation, rotate_points, sample_augmentation, shift_grid
from flowcore.train.config import AugmentConfig, DataConfig, ProxyConfig, TeacherTrainConfig


def epoch_pair_index(position: int, n: int, seed: int) -> int:
    """The pair at global sample ``position`` among ``n``: index ``position % n`` of epoch
    ``position // n``'s permutation, seeded with (seed, epoch) (module docstring)."""
    epoch, j = divmod(position, n)
    return int(np.random.default_rng([seed, epoch]).permutation(n)[j])


def stack_batch(items: list[tuple[np.ndarray, ...]]) -> tuple[torch.Tensor, ...]:
    """Per-sample tuples of arrays -> one (B, ...) tensor per position."""
    return tuple(torch.from_numpy(np.stack(parts)) for parts in zip(*items, strict=True))


class PairSource:
    """Frame pairs of several sequences, with a small LRU of loaded scans."""

    def __init__(
        self,
        data: DataConfig,
        spec: GridSpec,
        *,
        augment: AugmentConfig = AugmentConfig(),
        grid_config: GridConfig = GridConfig(),
        sequences: Seq[Sequence] | None = None,
        cache_frames: int = 64,
        proxy: ProxyConfig = ProxyConfig(),
        teacher: TeacherTrainConfig = TeacherTrainConfig(),
    ):
        self.spec, self.augment, self.grid_config = spec, augment, grid_config
        self.proxy = proxy
        self.teacher = teacher
        self._teacher_poses: dict[int, np.ndarray] = {}
        self._teacher_checks: dict[int, np.ndarray] = {}
        self.crop_cells = data.crop_cells
        if self.crop_cells is not None and self.crop_cells > min(spec.shape):
            raise ValueError(
                f"data.crop_cells {self.crop_cells} exceeds the grid ({spec.shape[0]} x {spec.shape[1]})"
            )
        if sequences is None:
            from flowcore.sources import open_sequence

            sequences = [open_sequence(s, None, seed=data.seed) for s in data.twin_sequences]
            sequences += [_open_replay(t, data.seed) for t in data.tracking_replay]
        self.sequences = list(sequences)
        self.pairs: list[tuple[int, int]] = []
        self._frames_used: list[int] = []
        for k, seq in enumerate(self.sequences):
            n = min(len(seq), data.frames_per_sequence)
            self._frames_used.append(n)
            self.pairs += [(k, i) for i in range(n - 1)]
        if not self.pairs:
            raise ValueError("no training pairs: every sequence has fewer than two frames")
        self._points: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._cache_frames = cache_frames

    def __len__(self) -> int:
        return len(self.pairs)

    def pair_index(self, position: int, seed: int) -> int:
        return epoch_pair_index(position, len(self.pairs), seed)

    def points(self, seq_k: int, i: int) -> np.ndarray:
        key = (seq_k, i)
        if key in self._points:
            self._points.move_to_end(key)
            return self._points[key]
        pts = self.sequences[seq_k].frame(i).points_lidar
        self._points[key] = pts
        if len(self._points) > self._cache_frames:
            self._points.popitem(last=False)
        return pts

    def sample(
        self,
        pair: int,
        aug: PairAugmentation,
        *,
        crop_origin: tuple[int, int] | None = None,
        with_proxy: bool = False,
        with_reference: bool = False,
        with_teacher: bool = False,
    ) -> tuple[np.ndarray, ...]:
        """Normalised layers (C,H,W) of both frames and their occupancy (1,H,W); with
        ``with_proxy`` also the proxy flows fw, bw (2,H,W) cells and weights (1,H,W)
        (:meth:`proxy_window`); with ``with_reference`` (instead) also the second frame's
        layers and occupancy WITHOUT the relative part of ``aug`` (the pair as it is, for
        the distillation teacher: :mod:`flowcore.train.distill`); with ``with_teacher``
        (instead) also the label-free teacher's forward flow (2,H,W) cells and its
        confidence on occupied cells (1,H,W) (:meth:`teacher_window`).

        With ``crop_origin`` (row, col) the window [row, row + crop_cells) x [col, col +
        crop_cells) of both frames' grids, so H = W = crop_cells.
        """
        k, i = self.pairs[pair]
        out = []
        second = (
            i + 1,
            aug.yaw_rad + aug.relative_yaw_rad,
            aug.shift_rows + aug.relative_shift_rows,
            aug.shift_cols + aug.relative_shift_cols,
        )
        images = []
        frames = [(i, aug.yaw_rad, aug.shift_rows, aug.shift_cols), second]
        if with_reference:
            frames.append((i + 1, aug.yaw_rad, aug.shift_rows, aug.shift_cols))
        for idx, yaw, rows, cols in frames:
            grid = compute_grid(
                rotate_points(self.points(k, idx), yaw), self.spec, config=self.grid_config
            )
            x = shift_grid(normalise_layers(grid), rows, cols)
            if with_proxy or with_teacher:
                from flowcore.eval.baselines import layer_image_u8

                images.append(shift_grid(layer_image_u8(grid)[None], rows, cols)[0])
            if crop_origin is not None:
                r0, c0 = crop_origin
                x = np.ascontiguousarray(x[:, r0 : r0 + self.crop_cells, c0 : c0 + self.crop_cells])
            out.append((x, (x[:1] > 0).astype(np.float32)))
        (x1, o1), (x2, o2) = out[:2]
        if with_reference:
            return x1, x2, o1, o2, *out[2]
        if with_teacher:
            return (x1, x2, o1, o2, *self.teacher_window(k, i, aug, images, crop_origin, o1))
        if not with_proxy:
            return x1, x2, o1, o2
        return (x1, x2, o1, o2, *self.proxy_window(*images, crop_origin, o1, o2))

    def teacher_motion(self, seq_k: int, i: int) -> np.ndarray:
        """(4, 4) T_{i+1}_from_i of sequence ``seq_k`` from the teacher's odometry (KISS-ICP
        over the frames this source uses, cached on disk)."""
        if seq_k not in self._teacher_poses:
            from flowcore.teacher.odometry import kiss_icp_poses

            seq = self.sequences[seq_k]
            self._teacher_poses[seq_k] = kiss_icp_poses(seq, range(0, self._frames_used[seq_k]))
        P = self._teacher_poses[seq_k]
        return np.linalg.inv(P[i + 1]) @ P[i]

    def teacher_trusted(self, seq_k: int, i: int) -> bool:
        """Whether pair (i, i+1)'s teacher odometry passes the label-free motion check
        (:mod:`flowcore.teacher.check`, ``teacher.max_motion_disagreement_m``); computed
        for the whole sequence once and cached on disk beside the poses."""
        limit = self.teacher.max_motion_disagreement_m
        if limit is None:
            return True
        return bool(self.teacher_disagreements(seq_k)[i] <= limit)

    def teacher_disagreements(self, seq_k: int) -> np.ndarray:
        """(pairs,) metres between the teacher odometry's and the grids' DIS-fit translation."""
        if seq_k not in self._teacher_checks:
            from flowcore.eval.baselines import layer_image_u8
            from flowcore.paths import cache_dir
            from flowcore.teacher.check import check_cache_name, sequence_disagreements_m

            self.teacher_motion(seq_k, 0)
            poses = self._teacher_poses[seq_k]
            grid_key = repr(self.grid_config)
            cache = cache_dir() / "teacher" / check_cache_name(poses, self.spec, grid_key)

            def image(j: int) -> np.ndarray:
                return layer_image_u8(
                    compute_grid(self.points(seq_k, j), self.spec, config=self.grid_config)
                )

            self._teacher_checks[seq_k] = sequence_disagreements_m(
                image, poses, self.spec, cache=cache
            )
        return self._teacher_checks[seq_k]

    def prepare_teacher(self) -> None:
        """Compute (or read from the cache) every sequence's teacher odometry and motion
        check up front (before worker processes that would each compute them)."""
        import sys

        limit = self.teacher.max_motion_disagreement_m
        for k, seq in enumerate(self.sequences):
            self.teacher_motion(k, 0)
            if limit is not None:
                d = self.teacher_disagreements(k)
                print(
                    f"flowviz train: teacher odometry of {seq.name}: {int((d > limit).sum())} of "
                    f"{len(d)} pairs fail the motion check (> {limit} m from the grids' "
                    f"flow fit; median {np.median(d):.2f} m), no teacher label there",
                    file=sys.stderr,
                )

    def teacher_window(self, seq_k, i, aug, images, crop_origin, occ_1):
        """The teacher's forward flow (2, h, w) float32 cells and confidence (1, h, w) on the
        occupied frame-1 cells of the window at ``crop_origin`` (None: whole grid) of the
        augmented pair; ``images``: both augmented full grids' (H, W) uint8 max-height
        images (:mod:`flowcore.teacher.window`)."""
        from flowcore.teacher.window import augmented_ego_flow, window_teacher

        H, W = images[0].shape
        n = self.crop_cells
        r0, c0 = crop_origin if crop_origin is not None else (0, 0)
        h, w = (n, n) if crop_origin is not None else (H, W)
        m = self.teacher.margin_cells
        region = (max(0, r0 - m), max(0, c0 - m), min(H, r0 + h + m), min(W, c0 + w + m))
        ego = augmented_ego_flow(
            self.teacher_motion(seq_k, i),
            self.spec,
            yaw_rad=aug.yaw_rad,
            shift=(aug.shift_rows, aug.shift_cols),
            relative_yaw_rad=aug.relative_yaw_rad,
            relative_shift=(aug.relative_shift_rows, aug.relative_shift_cols),
            region=region,
        )
        lab = window_teacher(
            images[0], images[1], ego, region, (r0, c0, r0 + h, c0 + w), self.teacher.labels
        )
        trusted = float(self.teacher_trusted(seq_k, i))
        return lab.flow, (lab.confidence[None] * occ_1 * trusted).astype(np.float32)

    def proxy_window(self, image_1, image_2, crop_origin, occ_1, occ_2):
        """The classical flow (``proxy.method``) of two (H, W) uint8 max-height images in
        the window at ``crop_origin`` (None: whole grid), computed on the window plus
        ``proxy.margin_cells`` (clamped) and cut to it: fw, bw (2, h, w) float32 cells and
        weights w_fw, w_bw (1, h, w): forward-backward consistent (UnFlow's thresholds),
        landing inside the computed area, on an occupied cell of their own frame."""
        from flowcore.eval.baselines import CV_FLOWS
        from flowcore.losses.occlusion import occlusion_mask
        from flowcore.losses.warp import border_mask

        H, W = image_1.shape
        n = self.crop_cells
        r0, c0 = crop_origin if crop_origin is not None else (0, 0)
        h, w = (n, n) if crop_origin is not None else (H, W)
        m = self.proxy.margin_cells
        R0, C0, R1, C1 = max(0, r0 - m), max(0, c0 - m), min(H, r0 + h + m), min(W, c0 + w + m)
        a, b = image_1[R0:R1, C0:C1], image_2[R0:R1, C0:C1]
        calc = CV_FLOWS[self.proxy.method]
        fw = torch.from_numpy(np.ascontiguousarray(calc(a, b).transpose(2, 0, 1)))[None]
        bw = torch.from_numpy(np.ascontiguousarray(calc(b, a).transpose(2, 0, 1)))[None]
        w_fw = (occlusion_mask(fw, bw) * border_mask(fw))[0]
        w_bw = (occlusion_mask(bw, fw) * border_mask(bw))[0]
        win = (slice(None), slice(r0 - R0, r0 - R0 + h), slice(c0 - C0, c0 - C0 + w))
        out = [t[0][win].numpy().astype(np.float32) for t in (fw, bw)]
        out += [
            (wt[win].numpy() * occ).astype(np.float32) for wt, occ in ((w_fw, occ_1), (w_bw, occ_2))
        ]
        return tuple(out)

    def batch(
        self,
        step: int,
        *,
        batch_size: int,
        rank: int = 0,
        world_size: int = 1,
        seed: int = 0,
        with_proxy: bool = False,
        with_teacher: bool = False,
    ):
        """(g1, g2) (B, C, H, W) and occupancies (B, 1, H, W) of this step and rank; with
        ``with_proxy`` then the proxy fw, bw (B, 2, H, W) and weights (B, 1, H, W); with
        ``with_teacher`` the teacher's flow (B, 2, H, W) and confidence (B, 1, H, W)."""
        items = []
        for k in range(batch_size):
            pair, aug, origin = self.draw((step * world_size + rank) * batch_size + k, seed)
            items.append(
                self.sample(
                    pair, aug, crop_origin=origin, with_proxy=with_proxy, with_teacher=with_teacher
                )
            )
        return stack_batch(items)

    def draw(
        self, position: int, seed: int
    ) -> tuple[int, PairAugmentation, tuple[int, int] | None]:
        """The pair, augmentation and window (row, col origin; None: whole grid) of global
        sample ``position`` (module docstring)."""
        rng = np.random.default_rng([seed, position, 1])
        aug = sample_augmentation(rng, self.augment, cell_m=self.spec.cell_m)
        origin = None
        if self.crop_cells is not None:
            h, w = self.spec.shape
            origin = (
                int(rng.integers(0, h - self.crop_cells + 1)),
                int(rng.integers(0, w - self.crop_cells + 1)),
            )
        return self.pair_index(position, seed), aug, origin


def _open_replay(tracking_seq: str, seed: int) -> Sequence:
    """A twin replaying a KITTI tracking sequence (needs the shared tracking labels)."""
    from flowcore.sim.twin import open_replay

    return open_replay(tracking_seq, seed=seed)
