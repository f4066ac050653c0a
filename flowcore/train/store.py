"""Precomputed training samples: grid windows and teacher labels on disk (issue 16).

A training step spends about a third of its time preparing its batch (gridding four
pairs of scans, and for the teacher recipe DIS both ways and the clusters per window:
``docs/results.md``, "Training speed"). The store computes a fixed set of samples once,
with exactly the code the step uses (:meth:`flowcore.train.data.PairSource.sample`), and
the step then reads them from memory-mapped files.

What is stored, per sample s (``h = w = data.crop_cells``):

- ``g1``, ``g2``: (S, C, h, w) float16, both frames' normalised layers (the inputs);
- with the teacher: ``teacher_flow`` (S, 2, h, w) float16 in cells, and
  ``teacher_confidence`` (S, 1, h, w) uint8 (confidence x 255, rounded);
- ``index.json``: the key, the sample count and, per sample, the pair, the augmentation
  and the window origin it was drawn with.

Occupancies are not stored: they are ``layer 0 > 0`` of the stored layers, as in the
step (float16 keeps every positive layer value positive).

Sample s is :meth:`PairSource.draw` at position s with the run's seed, so the store of
``samples_per_pair x len(pairs)`` samples is what the first ``samples_per_pair`` epochs
of an on-the-fly run would have drawn. Training reads sample ``epoch_pair_index(p, S,
seed)`` at global position p: every epoch of the store visits each sample once, in a new
order. Beyond the store's size the augmentations repeat; that is the price of the speed,
and ``samples_per_pair`` sets it.

The store lives under ``$FLOWVIZ_CACHE/train_store/<key>``; the key hashes everything the
samples depend on (data, grid, augmentation, teacher settings, seed, count and
:data:`STORE_VERSION`), so a changed config never reads stale samples. It is written
into a temporary folder and renamed when complete; an interrupted build leaves nothing
that a later run would read.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from flowcore.paths import cache_dir
from flowcore.train.data import PairSource, epoch_pair_index, stack_batch

STORE_VERSION = 2
CONFIDENCE_SCALE = 255.0


def store_key(config, n_samples: int) -> str:
    """Hex key of everything a store's samples depend on (``config``: a TrainConfig)."""
    parts = {
        "version": STORE_VERSION,
        "n_samples": n_samples,
        "seed": config.run.seed,
        "data": asdict(config.data),
        "grid": asdict(config.grid),
        "augment": asdict(config.augment),
        "teacher": asdict(config.teacher) if config.teacher.enabled else None,
    }
    parts["data"].pop("precompute_samples_per_pair", None)
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _fields(with_teacher: bool) -> tuple[str, ...]:
    return ("g1", "g2", "teacher_flow", "teacher_confidence") if with_teacher else ("g1", "g2")


def _shapes(n: int, channels: int, cells: int, with_teacher: bool) -> dict:
    shapes = {
        "g1": ((n, channels, cells, cells), np.float16),
        "g2": ((n, channels, cells, cells), np.float16),
    }
    if with_teacher:
        shapes["teacher_flow"] = ((n, 2, cells, cells), np.float16)
        shapes["teacher_confidence"] = ((n, 1, cells, cells), np.uint8)
    return shapes


class SampleStore:
    """A finished store, memory-mapped read-only. ``batch`` has PairSource's interface."""

    def __init__(self, root: Path):
        self.root = Path(root)
        meta = json.loads((self.root / "index.json").read_text())
        self.key, self.n = meta["key"], int(meta["n_samples"])
        self.with_teacher = bool(meta["with_teacher"])
        self.samples = meta["samples"]
        shapes = _shapes(self.n, meta["channels"], meta["cells"], self.with_teacher)
        self.arrays = {
            name: np.memmap(self.root / f"{name}.bin", dtype=dt, mode="r", shape=shape)
            for name, (shape, dt) in shapes.items()
        }

    def __len__(self) -> int:
        return self.n

    def item(self, s: int) -> tuple[np.ndarray, ...]:
        """Sample s as the step sees it: g1, g2 (C,h,w) float32, occupancies (1,h,w) and,
        with the teacher, its flow (2,h,w) cells and confidence (1,h,w) in [0, 1]."""
        a = self.arrays
        g1 = np.asarray(a["g1"][s], np.float32)
        g2 = np.asarray(a["g2"][s], np.float32)
        out = [g1, g2, (g1[:1] > 0).astype(np.float32), (g2[:1] > 0).astype(np.float32)]
        if self.with_teacher:
            out.append(np.asarray(a["teacher_flow"][s], np.float32))
            out.append(np.asarray(a["teacher_confidence"][s], np.float32) / CONFIDENCE_SCALE)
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
        """The step's batch (as :meth:`PairSource.batch`), read from the store."""
        if with_proxy:
            raise ValueError("the sample store holds no proxy flows (proxy.enabled)")
        if with_teacher and not self.with_teacher:
            raise ValueError(f"the sample store {self.root} holds no teacher labels")
        items = []
        for k in range(batch_size):
            position = (step * world_size + rank) * batch_size + k
            items.append(
                self.item(epoch_pair_index(position, self.n, seed))[: 6 if with_teacher else 4]
            )
        return stack_batch(items)


def _fill(root: Path, source: PairSource, positions, seed: int, with_teacher: bool, shapes) -> list:
    """Compute samples at ``positions`` into the store's (open, writable) files."""
    arrays = {
        name: np.memmap(root / f"{name}.bin", dtype=dt, mode="r+", shape=shape)
        for name, (shape, dt) in shapes.items()
    }
    records = []
    for s in positions:
        pair, aug, origin = source.draw(s, seed)
        parts = source.sample(pair, aug, crop_origin=origin, with_teacher=with_teacher)
        arrays["g1"][s] = parts[0]
        arrays["g2"][s] = parts[1]
        if with_teacher:
            arrays["teacher_flow"][s] = parts[4]
            conf = np.rint(np.clip(parts[5], 0.0, 1.0) * CONFIDENCE_SCALE)
            arrays["teacher_confidence"][s] = conf.astype(np.uint8)
        records.append(
            {
                "s": int(s),
                "pair": list(source.pairs[pair]),
                "aug": asdict(aug),
                "origin": None if origin is None else list(origin),
            }
        )
    for m in arrays.values():
        m.flush()
    return records


_WORKER_SOURCE: PairSource | None = None


def _init_worker(config) -> None:
    """One source per worker process (opening the sequences is not free)."""
    global _WORKER_SOURCE
    torch.set_num_threads(1)
    _WORKER_SOURCE = PairSource(
        config.data,
        config.grid,
        augment=config.augment,
        proxy=config.proxy,
        teacher=config.teacher,
    )


def _worker(args) -> list:
    root, positions, seed, with_teacher, shapes = args
    return _fill(Path(root), _WORKER_SOURCE, positions, seed, with_teacher, shapes)


def build_store(
    config,
    *,
    samples_per_pair: int,
    root: Path | None = None,
    workers: int | None = None,
    progress: bool = True,
    source: PairSource | None = None,
) -> SampleStore:
    """The store of ``config`` (a TrainConfig with ``data.crop_cells`` set), built unless
    a finished one with the same key exists. ``workers`` processes compute it, each with
    a source rebuilt from ``config`` (default: the cores, or 1 when ``source`` is given:
    1 computes in this process, with ``source``)."""
    if config.data.crop_cells is None:
        raise ValueError("a sample store needs data.crop_cells (training windows)")
    if config.proxy.enabled:
        raise ValueError("a sample store holds no proxy flows: disable proxy or precompute")
    if samples_per_pair < 1:
        raise ValueError(f"samples_per_pair must be >= 1, got {samples_per_pair}")
    src = source or PairSource(
        config.data,
        config.grid,
        augment=config.augment,
        proxy=config.proxy,
        teacher=config.teacher,
    )
    n = samples_per_pair * len(src)
    key = store_key(config, n)
    base = Path(root) if root is not None else cache_dir() / "train_store"
    final = base / key
    if (final / "index.json").is_file():
        return SampleStore(final)
    with_teacher = config.teacher.enabled
    if with_teacher:
        src.prepare_teacher()  # odometry and motion checks once, not once per worker
    cells = config.data.crop_cells
    channels = config.model.in_channels
    shapes = _shapes(n, channels, cells, with_teacher)
    tmp = base / f".{key}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        for name, (shape, dt) in shapes.items():
            np.memmap(tmp / f"{name}.bin", dtype=dt, mode="w+", shape=shape).flush()
        if workers is None:
            workers = 1 if source is not None else (os.cpu_count() or 1)
        t0 = time.perf_counter()
        if progress:
            print(
                f"flowviz train: precomputing {n} samples ({samples_per_pair} per pair) "
                f"into {final} with {workers} worker(s)",
                file=sys.stderr,
            )
        # samples in pair order, so that a chunk's consecutive samples share their scans
        # (the source keeps the last scans loaded); each is still written at its index
        order = sorted(range(n), key=lambda s: src.draw(s, config.run.seed)[0])
        chunks = [order[i : i + 32] for i in range(0, n, 32)]
        records: list = []
        if workers == 1:
            bar = _bar(len(chunks), progress)
            for c in chunks:
                records += _fill(tmp, src, c, config.run.seed, with_teacher, shapes)
                bar.update(1)
            bar.close()
        else:
            import multiprocessing as mp

            jobs = [(str(tmp), c, config.run.seed, with_teacher, shapes) for c in chunks]
            ctx = mp.get_context("spawn")
            with ctx.Pool(workers, initializer=_init_worker, initargs=(config,)) as pool:
                bar = _bar(len(chunks), progress)
                for r in pool.imap_unordered(_worker, jobs):
                    records += r
                    bar.update(1)
                bar.close()
        records.sort(key=lambda r: r["s"])
        meta = {
            "key": key,
            "n_samples": n,
            "samples_per_pair": samples_per_pair,
            "with_teacher": with_teacher,
            "channels": channels,
            "cells": cells,
            "build_s": round(time.perf_counter() - t0, 1),
            "samples": records,
        }
        (tmp / "index.json").write_text(json.dumps(meta))
        if final.exists():  # a concurrent build finished first: keep it
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.rename(final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return SampleStore(final)


def _bar(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc="precompute", unit="chunk", file=sys.stderr, disable=not enabled)
