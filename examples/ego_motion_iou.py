"""How much tracking IoU perfect ego motion buys: the eval pipeline's box propagation with
the TRUE ego-motion flow on every cell, beside zero flow and the shipped network.

    python examples/ego_motion_iou.py --frames 0:300

Prints one JSON object per row (method, iou_pct, ate_pct, are_1e3_deg_per_m). Twin 09,
frames 0-300 (docs/results.md): ego_motion_true 63.3 %, zero 61.6 %, shipped model 63.1 %:
the labelled boxes are the agents', so IoU beyond ~63 % needs their own motion.
"""

from __future__ import annotations

import argparse
import json

import torch

import flowcore.eval.runner as runner
from flowcore.cli.evaluate import parse_frames
from flowcore.conventions import invert_se3
from flowcore.grid.gt import ego_flow_cells, rasterise_gt
from flowcore.pipeline import FlowPipeline
from flowcore.sources import open_sequence
from flowcore.train.default import default_checkpoint_path


def ego_motion_true(inputs):
    """The twin's true ego motion as flow on every cell, both directions (cells)."""
    gt = rasterise_gt(inputs.frame_1, inputs.frame_2, inputs.spec)
    fw = ego_flow_cells(gt.T_2_from_1, inputs.spec)
    bw = ego_flow_cells(invert_se3(gt.T_2_from_1), inputs.spec)
    return torch.from_numpy(fw)[None].float(), torch.from_numpy(bw)[None].float()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seq", default="09")
    ap.add_argument("--frames", default="0:300")
    args = ap.parse_args()
    seq = open_sequence(args.seq)
    frames = parse_frames(args.frames, len(seq))
    # the runner's baseline table, swapped for these two rows
    runner.FLOW_BASELINES = {
        "ego_motion_true": ego_motion_true,
        "zero": runner.FLOW_BASELINES["zero"],
    }
    pipeline = FlowPipeline.from_checkpoint(default_checkpoint_path())
    out = runner.evaluate(seq, pipeline, frames=frames, baselines=True, kiss_icp=False)
    for r in out["rows"]:
        keys = ("method", "iou_pct", "ate_pct", "are_1e3_deg_per_m")
        print(json.dumps({k: r.get(k) for k in keys}))


if __name__ == "__main__":
    main()
