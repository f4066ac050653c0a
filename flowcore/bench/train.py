"""``flowviz bench train``: training steps per second of the default recipe
(``default_cpu_teacher``: the paper's objective plus the label-free teacher) against
today's implementation of the same step, in the same run, as ratios (issue 16).

Variants, each the same recipe, seed and pairs, timed from ``train_log.jsonl``'s
``step_s`` (median over the timed steps; the first ``WARMUP`` steps are not timed):

- ``reference``: the step as it ran before this benchmark existed: one thread, float32,
  each batch prepared in the step (gridding, the teacher's labels), the two directions
  as two network passes;
- ``fp32_all_cores``: every core (``os.cpu_count()``), float32, batches still prepared
  in the step, both directions in one pass;
- ``fp32_all_cores_store``: as above, batches read from the precomputed sample store
  (:mod:`flowcore.train.store`): the default recipe in float32;
- ``default``: the default recipe as shipped: every core, the store, ``run.bf16: auto``
  (bf16 autocast where the CPU has bf16 units and torch dispatches at an AVX-512 level;
  float32 elsewhere).

The benchmark trains on the recipe's sequences cut to ``FRAMES`` frames each (its store
then holds ``samples_per_pair`` x 8 x (FRAMES - 1) samples, built untimed before the
timed runs); the step's cost does not depend on how many pairs there are.

``ratio_*`` is the reference's seconds per step over the variant's (above 1 = faster).
The issue's goal is 3x in fp32 on two cores.
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

WARMUP = 3
RECIPE = "default_cpu_teacher"
FRAMES = 9


def _time(config, steps: int) -> dict:
    from flowcore.train.loop import train

    with tempfile.TemporaryDirectory(prefix="flowviz-bench-train-") as d:
        train(config, d, steps=WARMUP + steps, progress=False)
        log = [json.loads(x) for x in (Path(d) / "train_log.jsonl").read_text().splitlines()]
    times = [r["step_s"] for r in log if r["step"] > WARMUP]
    med = statistics.median(times)
    return {
        "s_per_step_median": round(med, 4),
        "steps_per_s": round(1.0 / med, 3),
        "steps": len(times),
    }


def run(*, repeats: int = 12) -> dict:
    import torch

    from flowcore.train.config import load_train_config, shipped_config_path
    from flowcore.train.loop import _use_bf16

    base = load_train_config(shipped_config_path(RECIPE))
    cores = os.cpu_count() or 1
    schedule = dataclasses.replace(base.schedule, max_steps=None)
    per_pair = base.data.precompute_samples_per_pair or 4
    data = dataclasses.replace(base.data, frames_per_sequence=FRAMES)

    def variant(threads: int, bf16: str, *, store: bool, one_pass: bool):
        run_cfg = dataclasses.replace(
            base.run,
            num_threads=threads,
            bf16=bf16,
            checkpoint_every=10**6,
            keep_every=None,
            directions_in_one_pass=one_pass,
        )
        d = dataclasses.replace(data, precompute_samples_per_pair=per_pair if store else 0)
        return dataclasses.replace(base, run=run_cfg, schedule=schedule, data=d)

    out: dict = {"bench": "train", "recipe": RECIPE, "batch_size": base.schedule.batch_size}
    out["crop_cells"] = base.data.crop_cells
    out["frames_per_sequence"] = FRAMES
    variants = {
        "reference": variant(1, "off", store=False, one_pass=False),
        "fp32_all_cores": variant(cores, "off", store=False, one_pass=True),
        "fp32_all_cores_store": variant(cores, "off", store=True, one_pass=True),
        "default": variant(cores, "auto", store=True, one_pass=True),
    }
    from flowcore.train.store import build_store

    t0 = time.perf_counter()
    build_store(variants["default"], samples_per_pair=per_pair, progress=False)
    out["store_build_s"] = round(time.perf_counter() - t0, 1)
    for name, cfg in variants.items():
        out[name] = {
            "threads": cfg.run.num_threads,
            "bf16": _use_bf16(cfg.run.bf16, torch.device("cpu")),
            "store": cfg.data.precompute_samples_per_pair > 0,
            "directions_in_one_pass": cfg.run.directions_in_one_pass,
            **_time(cfg, repeats),
        }
    ref = out["reference"]["s_per_step_median"]
    for name in ("fp32_all_cores", "fp32_all_cores_store", "default"):
        out[f"ratio_{name}"] = round(ref / out[name]["s_per_step_median"], 2)
    out["goal_ratio_fp32_two_cores"] = 3.0
    out["bf16"] = out["default"]["bf16"]
    out["precision"] = "bf16 autocast (default variant)" if out["bf16"] else "fp32"
    torch.set_num_threads(cores)
    return out
