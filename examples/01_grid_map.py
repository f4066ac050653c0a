"""Grid-map one scan of the synthetic twin and save a PNG per layer.

python examples/01_grid_map.py --out /tmp/grid_layers
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flowcore.grid import compute_grid
from flowcore.grid.render import save_layer_pngs
from flowcore.sim.twin import open_twin


def main(out: Path, seq: str = "09", frame: int = 0) -> None:
    scan = open_twin(seq).frame(frame)
    grid = compute_grid(scan.points_lidar)
    for path in save_layer_pngs(grid, out):
        print(path)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("grid_layers"))
    p.add_argument("--seq", default="09")
    p.add_argument("--frame", type=int, default=0)
    a = p.parse_args()
    main(a.out, a.seq, a.frame)
