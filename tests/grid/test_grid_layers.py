"""compute_grid on hand-built scans: cells, counts, heights, intensity, edge cases, real scans."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import LIDAR_HEIGHT_M
from flowcore.grid import LAYER_NAMES, GridConfig, GridMap, GridSpec, GroundConfig, compute_grid

FLAT = GridConfig(ground=GroundConfig(method="flat"))
SPEC = GridSpec()


def _point_in_cell(spec: GridSpec, row: int, col: int, frac=(0.3, -0.2)) -> np.ndarray:
    """x, y of a point inside cell (row, col), offset from the centre by frac of a cell."""
    return spec.colrow_to_xy(np.array([[col + frac[0], row + frac[1]]]))[0]


def test_one_point_per_known_cell_lands_there_with_its_values():
    cells = [(0, 0), (10, 390), (199, 200), (200, 199), (399, 399), (57, 123)]
    pts = []
    for k, (r, c) in enumerate(cells):
        x, y = _point_in_cell(SPEC, r, c)
        pts.append([x, y, -LIDAR_HEIGHT_M + 0.1 * (k + 1), 0.1 * k])
    grid = compute_grid(np.array(pts, np.float32), SPEC, config=FLAT)
    assert grid.layers.shape == (5, 400, 400) and grid.layers.dtype == np.float32
    assert grid.layer_names == LAYER_NAMES
    count = grid.layer("count")
    assert count.sum() == len(cells)
    for k, (r, c) in enumerate(cells):
        assert count[r, c] == 1
        # flat ground at -1.73: heights above ground are the offsets put in
        assert grid.layer("min_height")[r, c] == pytest.approx(0.1 * (k + 1), abs=1e-5)
        assert grid.layer("max_height")[r, c] == pytest.approx(0.1 * (k + 1), abs=1e-5)
        assert grid.layer("mean_intensity")[r, c] == pytest.approx(0.1 * k, abs=1e-6)
    empty = count == 0
    for name in ("min_height", "max_height", "mean_intensity"):
        assert np.all(grid.layer(name)[empty] == 0)


def test_points_sharing_a_cell_give_count_min_max_and_mean():
    x, y = _point_in_cell(SPEC, 120, 250)
    x2, y2 = _point_in_cell(SPEC, 120, 250, frac=(-0.4, 0.45))
    pts = np.array(
        [[x, y, -1.0, 0.2], [x2, y2, -1.5, 0.6], [x, y, 0.5, 0.4]],
        np.float32,
    )
    grid = compute_grid(pts, SPEC, config=FLAT)
    assert grid.layer("count")[120, 250] == 3
    assert grid.layer("min_height")[120, 250] == pytest.approx(-1.5 + LIDAR_HEIGHT_M, abs=1e-5)
    assert grid.layer("max_height")[120, 250] == pytest.approx(0.5 + LIDAR_HEIGHT_M, abs=1e-5)
    assert grid.layer("mean_intensity")[120, 250] == pytest.approx(0.4, abs=1e-6)


def test_axes_forward_is_up_left_is_left():
    # 10 m ahead lands in the upper half on the centre column; 10 m to the left on the left
    pts = np.array([[10.0, 0.01, -1.7, 0.5], [0.01, 10.0, -1.7, 0.5]], np.float32)
    count = compute_grid(pts, SPEC, config=FLAT).layer("count")
    rows, cols = np.nonzero(count)
    order = np.argsort(rows)
    assert (rows[order][0], cols[order][0]) == (133, 199)  # ahead: row (30 - 10) / 0.15 = 133.3
    assert (rows[order][1], cols[order][1]) == (199, 133)  # left: column 133


def test_cell_boundaries_follow_the_spec_exactly():
    # a point exactly on a boundary belongs to the cell of GridSpec.xy_to_index
    xy = np.array([[11.55, 8.43], [-2.7, 7.05], [29.85, -29.85], [30.0, 0.0], [-29.999, 0.0]])
    pts = np.concatenate([xy, np.full((len(xy), 1), -1.7), np.full((len(xy), 1), 0.1)], 1).astype(
        np.float32
    )
    grid = compute_grid(pts, SPEC, config=FLAT)
    r, c, inside = SPEC.xy_to_index(pts[:, :2].astype(np.float64))
    expected = np.zeros(SPEC.shape)
    np.add.at(expected, (r[inside], c[inside]), 1)
    np.testing.assert_array_equal(grid.layer("count"), expected)


def test_spec_flat_index_agrees_with_xy_to_index_and_round_trips():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-35, 35, (20000, 2))
    xy[:5000] = np.round(xy[:5000] / 0.15) * 0.15  # many points exactly on boundaries
    r, c, inside = SPEC.xy_to_index(xy)
    for dtype in (np.float32, np.float64):
        xy_t = xy.astype(dtype)
        r_t, c_t, inside_t = SPEC.xy_to_index(xy_t.astype(np.float64))
        flat, inside_f = SPEC.xy_to_flat_index(xy_t[:, 0], xy_t[:, 1])
        np.testing.assert_array_equal(inside_f, inside_t)
        np.testing.assert_array_equal(flat[inside_f], (r_t * SPEC.size + c_t)[inside_t])
    # cell centre -> metres -> the same cell
    rc = np.stack([c[inside], r[inside]], 1).astype(np.float64)
    back = SPEC.xy_to_index(SPEC.colrow_to_xy(rc))
    np.testing.assert_array_equal(back[0], r[inside])
    np.testing.assert_array_equal(back[1], c[inside])
    np.testing.assert_allclose(SPEC.xy_to_colrow(SPEC.colrow_to_xy(rc)), rc, atol=1e-9)


def test_empty_scan_gives_a_valid_all_zero_grid():
    grid = compute_grid(np.zeros((0, 4), np.float32), SPEC)
    assert isinstance(grid, GridMap)
    assert grid.layers.shape == (5, 400, 400)
    assert not grid.layers.any()
    assert not grid.observed.any()
    np.testing.assert_allclose(grid.ground_z_lidar, -LIDAR_HEIGHT_M)


def test_points_outside_the_grid_are_ignored_and_bad_rows_dropped():
    pts = np.array(
        [
            [31.0, 0.0, -1.7, 0.3],
            [0.0, -30.5, -1.7, 0.3],
            [5.0, 5.0, -1.7, 0.3],
            [np.nan, 1.0, 0.0, 0.1],
            [2.0, np.inf, 0.0, 0.1],
        ],
        np.float32,
    )
    grid = compute_grid(pts, SPEC, config=FLAT)
    assert grid.layer("count").sum() == 1
    assert np.isfinite(grid.layers).all()


@pytest.mark.parametrize("shape", [(10,), (10, 3), (10, 5), (2, 4, 1)])
def test_bad_shapes_raise_with_the_shape(shape):
    with pytest.raises(ValueError, match=str(shape).replace("(", r"\(").replace(")", r"\)")):
        compute_grid(np.zeros(shape, np.float32))


def test_other_specs_and_dtypes():
    spec = GridSpec(extent_m=20.0, cell_m=0.5)
    pts = np.array([[1.0, 1.0, -1.0, 0.5], [9.9, -9.9, -1.0, 0.5]], np.float64)
    grid = compute_grid(pts, spec, config=FLAT)
    assert grid.layers.shape == (5, 40, 40)
    assert grid.layer("count").sum() == 2
    with pytest.raises(KeyError, match="no layer"):
        grid.layer("nope")


def test_real_scans_counts_sum_to_points_in_range(shared_kitti):
    from flowcore.kitti.formats import read_velodyne_bin

    paths = sorted((shared_kitti / "raw_scans/velodyne_points/data").glob("*.bin"))
    assert paths
    for path in paths[:2]:
        pts = read_velodyne_bin(path)
        grid = compute_grid(pts, SPEC)
        in_range = (np.abs(pts[:, 0].astype(np.float64)) < 30) & (
            np.abs(pts[:, 1].astype(np.float64)) < 30
        )
        # |x| < 30 misses only points exactly on the outer boundary, which the grid's
        # half-open cells (x in (-30, 30]) count on one side
        assert abs(grid.layer("count").sum() - in_range.sum()) <= np.sum(
            np.isclose(np.abs(pts[:, :2]), 30.0)
        )
        r, c, inside = SPEC.xy_to_index(pts[:, :2].astype(np.float64))
        assert grid.layer("count").sum() == inside.sum()
        # a real street: most of the observed ground lies within +-0.3 m of the estimate
        count = grid.layer("count")
        near = count > 0
        low = grid.layer("min_height")[near]
        assert np.mean(np.abs(low) < 0.3) > 0.5
        assert 0.2 < grid.observed.mean() < 0.8


def test_grid_config_round_trips_through_plain_dicts():
    from flowcore.config_io import from_dict, to_dict
    from flowcore.grid import ShadowConfig

    config = GridConfig(
        ground=GroundConfig(bands_m=(0.8, 0.4)), shadow=ShadowConfig(azimuth_bins=900)
    )
    assert from_dict(GridConfig, to_dict(config)) == config
    with pytest.raises(ValueError, match="unknown"):
        from_dict(GridConfig, {"ground": {"tiles": 3}})
