"""Tiled inference: tiles cover the grid, seams blend, and a local flow is unchanged."""

import pytest
import torch

from flowcore.model.tiling import blend_ramp, tile_starts, tiled_flow


@pytest.mark.parametrize(
    "size,tile,overlap", [(400, 144, 16), (400, 128, 32), (130, 64, 8), (64, 64, 16)]
)
def test_tiles_cover_the_axis_and_end_flush(size, tile, overlap):
    starts = tile_starts(size, tile, overlap)
    assert starts[0] == 0 and starts[-1] + tile == max(size, tile)
    covered = torch.zeros(size, dtype=torch.bool)
    for s in starts:
        covered[s : s + tile] = True
    assert covered.all()
    assert all(b - a <= tile - overlap for a, b in zip(starts, starts[1:], strict=False))


def test_400_cells_in_144_tiles_is_three_per_axis():
    assert tile_starts(400, 144, 16) == [0, 128, 256]


def test_bad_tile_arguments_are_refused():
    with pytest.raises(ValueError):
        tile_starts(100, 16, 16)
    with pytest.raises(ValueError):
        tile_starts(100, 0, 0)


def test_blend_ramp_is_one_inside_and_positive_at_the_ends():
    r = blend_ramp(144, 16)
    assert r[16:-16].eq(1).all() and (r > 0).all() and r[0] == pytest.approx(0.5 / 16)


def _local_flow(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """A per-cell function of both inputs: identical on tiles and on the whole grid."""
    return torch.stack([a[:, 0] - b[:, 1], a[:, 2] * b[:, 0]], dim=1)


def test_a_local_flow_is_the_same_tiled_and_whole():
    torch.manual_seed(0)
    x1, x2 = torch.rand(2, 3, 150, 170), torch.rand(2, 3, 150, 170)
    fw, bw = tiled_flow(_local_flow, x1, x2, tile=64, overlap=12)
    assert fw.shape == (2, 2, 150, 170) and bw.shape == (2, 2, 150, 170)
    torch.testing.assert_close(fw, _local_flow(x1, x2))
    torch.testing.assert_close(bw, _local_flow(x2, x1))


def test_seams_blend_a_position_dependent_flow_continuously():
    """Each tile sees its own origin as 0: the blend of overlapping tiles stays within the
    tiles' values and the result has no jump larger than the tiles' own disagreement."""

    def ramp_flow(a, b):
        h, w = a.shape[-2:]
        cols = torch.arange(w, dtype=a.dtype).expand(a.shape[0], 1, h, w)
        return torch.cat([cols, torch.zeros_like(cols)], dim=1)

    x = torch.zeros(1, 1, 32, 200)
    fw, _ = tiled_flow(ramp_flow, x, x, tile=64, overlap=16)
    row = fw[0, 0, 0]
    assert torch.isfinite(row).all() and row.min() >= 0 and row.max() <= 63
    jumps = (row[1:] - row[:-1]).abs()
    assert jumps.max() < 64 / 16 + 1  # a ramp over the overlap, not a 48-cell step


def test_a_grid_no_larger_than_a_tile_is_one_pass():
    calls = []

    def fn(a, b):
        calls.append(a.shape)
        return _local_flow(a, b)

    x1, x2 = torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64)
    tiled_flow(fn, x1, x2, tile=64)
    assert calls == [torch.Size([2, 3, 64, 64])]


def test_tiles_are_spread_evenly_with_at_least_the_overlap():
    from flowcore.model.tiling import axis_overlap

    starts = tile_starts(400, 160, 16)
    assert starts == [0, 120, 240] and axis_overlap(starts, 160) == 40
    assert axis_overlap([0], 160) == 0


def test_default_tile_is_the_window_plus_16_rounded_to_the_stride():
    from flowcore.pipeline import default_tile_cells

    assert default_tile_cells(128, 32) == 160
    assert default_tile_cells(None, 32) is None
