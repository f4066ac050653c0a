"""The variants of the ego registration of ``docs/model.md`` ("Refinement after the rigid fit"),
each scored by the eval's own ``evaluate`` on twin 08 (the validation twin), model row.

    python examples/refine_variants.py [VARIANT ...] [--frames A:B]

Variants: ``objects`` (no ego registration), ``s21`` (sigma 2, 1; Huber 0.1 m),
``yaw_kept`` (the network's yaw, the registered translation), ``s05`` (sigma 2, 1, 0.5;
Huber 0.1), ``s025`` (sigma 2, 1, 0.5, 0.25; Huber 0.1), ``shipped`` (sigma 2, 1, 0.5;
Huber 0.05). About 8 minutes per variant on one core for frames 0-200.
"""

from __future__ import annotations

import argparse
import functools

import numpy as np
import torch

import flowcore.pipeline as pipeline_module
from flowcore.eval.runner import evaluate
from flowcore.refine import refine_ego
from flowcore.sources import open_sequence


def _yaw_kept(h1, h2, cells, T0, spec, **kw):
    T = refine_ego(h1, h2, cells, T0, spec, sigmas_cells=(2.0, 1.0, 0.5), huber_m=0.1)
    out = np.array(T0, dtype=np.float64, copy=True)
    out[:2, 3] = T[:2, 3]
    return out


VARIANTS = {
    "objects": None,
    "s21": functools.partial(refine_ego, sigmas_cells=(2.0, 1.0), huber_m=0.1),
    "yaw_kept": _yaw_kept,
    "s05": functools.partial(refine_ego, sigmas_cells=(2.0, 1.0, 0.5), huber_m=0.1),
    "s025": functools.partial(refine_ego, sigmas_cells=(2.0, 1.0, 0.5, 0.25), huber_m=0.1),
    "shipped": refine_ego,
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--frames", default="0:200")
    args = ap.parse_args()
    a, b = (int(x) for x in args.frames.split(":"))
    torch.set_num_threads(1)
    seq = open_sequence("08")
    keys = ("are_1e3_deg_per_m", "ate_pct", "iou_pct", "epe_static", "epe_moving")
    print("| variant | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for name in args.variants:
        fn = VARIANTS[name]
        mode = "objects" if fn is None else "ego_objects"
        pipeline_module.refine_ego = fn if fn is not None else refine_ego
        pipe = pipeline_module.FlowPipeline.from_checkpoint(None, tile_cells=160, refine=mode)
        out = evaluate(seq, pipe, frames=range(a, b), progress=False, kiss_icp=False)
        row = {r["method"]: r for r in out["rows"]}["model"]
        cells = ("-" if row[k] is None else f"{row[k]:.4f}" for k in keys)  # no 100 m segment
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    pipeline_module.refine_ego = refine_ego
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
