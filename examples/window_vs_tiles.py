"""Static EPE of a grid network on the windows it was trained on against the tiled whole
grid (docs/campaign.md, "The lead for the next session").

    python examples/window_vs_tiles.py [CHECKPOINT ...] [--seq 08] [--tile 160] [--overlap 16]

Per checkpoint ("default" = the shipped network), on every 9th pair of frames 0-100 of a
twin sequence (08, the validation sequence, unless told): the mean end-point error in
metres over the ground truth's static occupied cells, (a) with the pipeline's tiles over
the whole grid and (b) with the network run alone on nine non-overlapping 128-cell
windows, scored on their inner 96 cells (content near a window's edge may have left it).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from flowcore.grid.gt import rasterise_gt
from flowcore.model.flownetc import upsample_flow
from flowcore.pipeline import FlowPipeline
from flowcore.sources import open_sequence

WINDOW, EDGE = 128, 16
ORIGINS = (8, 136, 264)


def static_epe_m(pipe: FlowPipeline, seq, pairs) -> dict[str, float]:
    sums = {"tiles": [0.0, 0], "windows": [0.0, 0]}
    inner = np.zeros((WINDOW, WINDOW), bool)
    inner[EDGE:-EDGE, EDGE:-EDGE] = True
    for i in pairs:
        f1, f2 = seq.frame(i), seq.frame(i + 1)
        x1, _ = pipe.tensors(pipe.grids(f1))
        x2, _ = pipe.tensors(pipe.grids(f2))
        gt = rasterise_gt(f1, f2, pipe.spec)
        static = (gt.valid > 0) & (gt.moving_mask > 0.5)
        fw, _ = pipe.infer(x1, x2)
        e = np.linalg.norm(fw[0].numpy() - gt.flow, axis=0)
        sums["tiles"][0] += float(e[static].sum())
        sums["tiles"][1] += int(static.sum())
        for r0 in ORIGINS:
            for c0 in ORIGINS:
                win = (slice(None), slice(None), slice(r0, r0 + WINDOW), slice(c0, c0 + WINDOW))
                with torch.inference_mode():
                    w = upsample_flow(pipe.model(x1[win], x2[win])[0].float(), (WINDOW, WINDOW))
                m = static[win[2:]] & inner
                ew = np.linalg.norm(w[0].numpy() - gt.flow[win[1:]], axis=0)
                sums["windows"][0] += float(ew[m].sum())
                sums["windows"][1] += int(m.sum())
    return {k: round(s / max(n, 1) * pipe.spec.cell_m, 4) for k, (s, n) in sums.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="*", default=["default"])
    ap.add_argument("--seq", default="08")
    ap.add_argument("--tile", type=int, default=160)
    ap.add_argument("--overlap", type=int, default=16)
    args = ap.parse_args()
    torch.set_num_threads(1)
    seq = open_sequence(args.seq, None, seed=0)
    pairs = range(0, min(99, len(seq) - 1), 9)
    for ck in args.checkpoints:
        pipe = FlowPipeline.from_checkpoint(
            None if ck == "default" else ck,
            tile_cells=args.tile,
            tile_overlap_cells=args.overlap,
        )
        print(ck, static_epe_m(pipe, seq, pairs), "m")


if __name__ == "__main__":
    main()
