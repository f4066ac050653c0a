"""What the shipped checkpoint has and has not learned, probed with exact grid shifts.

A grid map of twin 09 and the same map shifted by whole cells: the true flow is that shift
everywhere the map is occupied. The shipped network follows a shift along the rows and
across them. The step-2525 `default_cpu` network, shipped until 2026-12-13, followed only
the first (docs/results.md, "What the network has not learned").
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowcore.grid import compute_grid, normalise_layers
from flowcore.grid.spec import GridSpec
from flowcore.pipeline import FlowPipeline

# a trained network's numbers, or float kernels: CI also runs these on an emulated AVX2 CPU
pytestmark = pytest.mark.numerics

SPEC = GridSpec(extent_m=19.2, cell_m=0.15)  # one training window (128 cells)


@pytest.fixture(scope="module")
def window():
    """The shipped pipeline on one 128-cell window, and twin 09 frame 20's grid (1, C, H, W)."""
    from flowcore.sim.twin import open_twin

    torch.manual_seed(0)
    pipe = FlowPipeline.from_checkpoint(None, spec=SPEC)
    frame = open_twin("09").frame(20)
    return pipe, torch.from_numpy(normalise_layers(compute_grid(frame.points_lidar, SPEC)))[None]


@pytest.fixture(scope="module")
def probe(window):
    pipe, x1 = window
    occ = (x1[0, 0] > 0).numpy()
    inner = np.zeros_like(occ)
    inner[32:96, 32:96] = True  # away from the wrapped edges of the roll

    def mean_flow(rows: int, cols: int) -> np.ndarray:
        x2 = torch.roll(x1, shifts=(rows, cols), dims=(-2, -1))
        fw, _ = pipe.infer(x1, x2)
        return fw[0].numpy()[:, occ & inner].mean(axis=1)  # (d_col, d_row) in cells

    return mean_flow


def test_follows_a_shift_along_the_rows(probe):
    d_col, d_row = probe(5, 0)
    assert abs(d_row - 5.0) < 1.0 and abs(d_col) < 0.5


def test_follows_a_shift_across_the_rows(probe):
    # The step-2525 network (shipped until 2026-12-13) answered this with no flow; the
    # shipped network comes from default_cpu_aug, trained with shifts across the rows.
    d_col, d_row = probe(0, 5)
    assert abs(d_col - 5.0) < 1.0 and abs(d_row) < 0.5


def test_its_correlation_does_see_a_shift_across_the_rows(window):
    """For a 10-column shift, the correlation channel one step (2 conv3 cells = 16 grid
    cells) towards the shift responds more than the zero displacement, and much more
    than the channel one step the other way. (The step-2525 network's did too, 2.9x,
    although its decoder turned none of it into flow: docs/results.md, distillation.)"""
    from flowcore.train.blur import blur_layers

    pipe, x1 = window
    model = pipe.model
    x1 = blur_layers(x1, 2.0)
    x2 = torch.roll(x1, shifts=(0, 10), dims=(-2, -1))
    with torch.no_grad():
        f1, f2 = (model.feature_encoder(x)["conv3"] for x in (x1, x2))
        corr = model.correlation_fn(f1, f2)[0]
    n = int(round(corr.shape[0] ** 0.5))
    k = n // 2
    c = corr.view(n, n, *corr.shape[-2:])[:, :, 4:12, 4:12].mean(dim=(-1, -2))
    towards, zero, away = float(c[k, k + 1]), float(c[k, k]), float(c[k, k - 1])
    assert towards > 1.2 * zero and towards > 3 * abs(away)
