"""How far a network's own rigid fit over- or under-scales the ego translation on twin 08
(the validation twin), against the twin's true poses (docs/campaign.md, sixth session).

    python examples/translation_scale.py [CHECKPOINT[@BLUR] ...] [--every N]

For every ``N``-th pair of frames 0-200, the pipeline without refinement (``refine="none"``:
the network's flow and its weighted rigid fit, as the ``network`` row of ``flowviz eval``)
gives T_2_from_1; its x-y translation length over the true one's is the pair's ratio. It
prints the median, the range and the median lateral error (m). ``default`` is the shipped
checkpoint; ``@BLUR`` runs the network on inputs blurred at that sigma in cells
(``FlowPipeline.input_blur_sigma_cells``). One thread, about 10 s per checkpoint.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from flowcore.conventions import invert_se3
from flowcore.pipeline import FlowPipeline
from flowcore.sources import open_sequence


def translation_ratios(pipe: FlowPipeline, every: int) -> tuple[np.ndarray, np.ndarray]:
    """(ratios (P,), lateral errors m (P,)) over every ``every``-th pair of twin 08 0-200."""
    seq = open_sequence("08")
    poses = seq.poses()
    ratios, lateral = [], []
    for i in range(0, 199, every):
        r = pipe.run(seq.frame(i), seq.frame(i + 1))
        T_true = invert_se3(poses[i + 1]) @ poses[i]
        ratios.append(np.linalg.norm(r.T_2_from_1[:2, 3]) / np.linalg.norm(T_true[:2, 3]))
        lateral.append(r.T_2_from_1[1, 3] - T_true[1, 3])
    return np.array(ratios), np.array(lateral)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="*", default=["default"])
    ap.add_argument("--every", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(
        "| network | blur sigma cells | translation ratio median (min-max) | lateral error median m |"
    )
    print("|---|---|---|---|")
    for spec in args.checkpoints:
        name, _, blur = spec.partition("@")
        pipe = FlowPipeline.from_checkpoint(
            None if name == "default" else name,
            tile_cells=160,
            refine="none",
            **({"input_blur_sigma_cells": float(blur)} if blur else {}),
        )
        ratios, lateral = translation_ratios(pipe, args.every)
        print(
            f"| {name} | {blur or 0} | {np.median(ratios):.4f} ({ratios.min():.3f}-{ratios.max():.3f}) "
            f"| {np.median(lateral):.4f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
