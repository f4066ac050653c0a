"""``flowviz bench train``: training steps per second of the default recipe
(``default_cpu_teacher``: the paper's objective plus the label-free teacher) against
today's implementation of the same step, in the same run, as ratios (issue 16).

Variants, each the same recipe, seed and pairs, timed from ``train_log.jsonl``'s
``step_s`` (median over the timed steps; the first ``WARMUP`` steps, which open the twins
and the teacher's odometry cache, are not timed):

- ``reference``: one thread, float32: the step as it ran before this benchmark existed;
- ``fp32_all_cores``: every core (``torch.get_num_threads()`` of the machine), float32;
- ``default``: every core, ``run.bf16: auto`` (bf16 autocast where the CPU has bf16
  units and torch dispatches at an AVX-512 level; float32 elsewhere).

``ratio_*`` is the reference's seconds per step over the variant's (above 1 = faster).
The issue's goal is 3x in fp32 on two cores.
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import tempfile
from pathlib import Path

WARMUP = 3
RECIPE = "default_cpu_teacher"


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

    def variant(threads: int, bf16: str):
        run_cfg = dataclasses.replace(
            base.run, num_threads=threads, bf16=bf16, checkpoint_every=10**6, keep_every=None
        )
        return dataclasses.replace(base, run=run_cfg, schedule=schedule)

    out: dict = {"bench": "train", "recipe": RECIPE, "batch_size": base.schedule.batch_size}
    out["crop_cells"] = base.data.crop_cells
    variants = {
        "reference": variant(1, "off"),
        "fp32_all_cores": variant(cores, "off"),
        "default": variant(cores, "auto"),
    }
    for name, cfg in variants.items():
        out[name] = {
            "threads": cfg.run.num_threads,
            "bf16": _use_bf16(cfg.run.bf16, torch.device("cpu")),
            **_time(cfg, repeats),
        }
    ref = out["reference"]["s_per_step_median"]
    for name in ("fp32_all_cores", "default"):
        out[f"ratio_{name}"] = round(ref / out[name]["s_per_step_median"], 2)
    out["goal_ratio_fp32_two_cores"] = 3.0
    out["bf16"] = out["default"]["bf16"]
    out["precision"] = "bf16 autocast (default variant)" if out["bf16"] else "fp32"
    torch.set_num_threads(cores)
    return out
