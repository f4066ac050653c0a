"""``flowviz gridmap SCAN.bin --out OUT.npz [--cell 0.15] [--extent 60]``: one scan's grid map.

The npz holds ``layers`` (C, H, W) float32 raw layers (flowcore.grid.layers), their
``layer_names``, the ``observed`` mask (H, W) uint8 (1 = a laser ray crossed the cell),
the ``ground_z_lidar`` (H, W) float32 used, and the grid's ``extent_m`` and ``cell_m``.
With ``--png DIR`` it also writes one image per layer.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from flowcore.errors import FlowvizError
from flowcore.fileio import ensure_writable_dir, output_errors


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scan", type=Path, help="KITTI Velodyne .bin scan (float32 x, y, z, reflectance)"
    )
    p.add_argument("--out", type=Path, required=True, help="output .npz")
    p.add_argument("--cell", type=float, default=0.15, help="cell size in metres (default 0.15)")
    p.add_argument("--extent", type=float, default=60.0, help="grid side in metres (default 60)")
    p.add_argument("--png", type=Path, default=None, help="also write <layer>.png images here")
    p.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")


def run(args: argparse.Namespace) -> int:
    from flowcore.grid.layers import compute_grid
    from flowcore.grid.spec import GridSpec
    from flowcore.kitti.formats import read_velodyne_bin

    try:
        spec = GridSpec(extent_m=args.extent, cell_m=args.cell)
    except ValueError as exc:
        raise FlowvizError(f"--extent/--cell: {exc}") from None
    out = args.out
    if out.suffix != ".npz":
        raise FlowvizError(f"{out}: output must end in .npz")
    if out.is_dir():
        raise FlowvizError(f"{out}: is a folder, expected an .npz file to write")
    ensure_writable_dir(out.parent)
    if args.png is not None:
        ensure_writable_dir(args.png)
    points = read_velodyne_bin(args.scan)
    grid = compute_grid(points, spec)
    with output_errors(out):
        np.savez_compressed(
            out,
            layers=grid.layers,
            layer_names=np.array(grid.layer_names),
            observed=grid.observed.astype(np.uint8),
            ground_z_lidar=grid.ground_z_lidar,
            extent_m=np.float64(spec.extent_m),
            cell_m=np.float64(spec.cell_m),
        )
    pngs = []
    if args.png is not None:
        from flowcore.grid.render import save_layer_pngs

        with output_errors(args.png):
            pngs = [str(p) for p in save_layer_pngs(grid, args.png)]
    count = grid.layer("count")
    summary = {
        "scan": str(args.scan),
        "out": str(out),
        "n_points": int(len(points)),
        "n_points_in_grid": int(count.sum()),
        "shape": list(grid.layers.shape),
        "layer_names": list(grid.layer_names),
        "occupied_cells": int((count > 0).sum()),
        "observed_cells": int(grid.observed.sum()),
        "pngs": pngs,
    }
    if args.json:
        import json

        print(json.dumps(summary))
    else:
        print(
            f"{out}: {summary['shape']} layers, {summary['n_points_in_grid']} of {summary['n_points']} points in the grid",
            file=sys.stderr,
        )
    return 0
