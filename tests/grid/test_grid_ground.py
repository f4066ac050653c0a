"""Ground estimate: flat, sloped, with obstacles and multipath outliers."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import LIDAR_HEIGHT_M
from flowcore.grid import GridSpec, GroundConfig
from flowcore.grid.ground import estimate_ground_z

SPEC = GridSpec()
H = LIDAR_HEIGHT_M


def _min_z(surface_z: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    return np.where(occupied, surface_z, np.inf).astype(np.float32)


def _centres():
    xy = SPEC.cell_centres_xy()
    return xy[..., 0], xy[..., 1]


def test_flat_method_is_the_mounting_height():
    g = estimate_ground_z(
        np.full(SPEC.shape, np.inf, np.float32), SPEC, config=GroundConfig(method="flat")
    )
    assert g.shape == SPEC.shape and g.dtype == np.float32
    np.testing.assert_array_equal(g, np.float32(-H))


def test_empty_grid_falls_back_to_the_prior():
    g = estimate_ground_z(np.full(SPEC.shape, np.inf, np.float32), SPEC)
    np.testing.assert_allclose(g, -H, atol=1e-6)


def test_a_sloped_road_with_a_pitched_sensor_is_followed():
    # ground rising 3 % forwards and 1 % to the left: 0.9 m over 30 m
    x, y = _centres()
    surface = -H + 0.03 * x + 0.01 * y
    rng = np.random.default_rng(0)
    occupied = rng.random(SPEC.shape) < 0.3
    g = estimate_ground_z(_min_z(surface, occupied), SPEC)
    # within 5 cm everywhere, though the flat prior is off by up to 1.2 m
    assert np.abs(g - surface).max() < 0.05
    assert np.abs(-H - surface).max() > 1.0


def test_cars_walls_and_canopy_do_not_lift_the_ground():
    x, y = _centres()
    surface = np.full(SPEC.shape, -H)
    occupied = np.random.default_rng(1).random(SPEC.shape) < 0.25
    min_z = surface.copy()
    car = (np.abs(x - 10) < 2.1) & (np.abs(y - 4) < 0.9)
    min_z[car] = -H + 1.5  # roof only: the road under the car is not seen
    occupied |= car
    building = (x > 15) & (y > 12)  # a block of only facade and roof points
    min_z[building] = -H + np.random.default_rng(2).uniform(0.5, 8.0, building.sum())
    occupied[building] = True
    canopy = (x < -10) & (x > -20) & (np.abs(y) < 6)
    min_z[canopy] = -H + 4.0
    occupied[canopy] = True
    g = estimate_ground_z(_min_z(min_z, occupied), SPEC)
    assert np.abs(g - surface).max() < 0.1


def test_multipath_returns_below_the_road_do_not_pull_it_down():
    x, _ = _centres()
    surface = np.full(SPEC.shape, -H, np.float32)
    rng = np.random.default_rng(3)
    occupied = rng.random(SPEC.shape) < 0.3
    min_z = surface.copy()
    ghost = occupied & (rng.random(SPEC.shape) < 0.02)  # 2 % of cells with a return 3 m down
    min_z[ghost] = -H - 3.0
    g = estimate_ground_z(_min_z(min_z, occupied), SPEC)
    assert np.abs(g - surface).max() < 0.05


def test_a_tile_size_that_does_not_divide_the_grid():
    spec = GridSpec(extent_m=20.0, cell_m=0.5)  # 40 cells, tiles of 7 cells
    xy = spec.cell_centres_xy()
    surface = -H + 0.02 * xy[..., 0]
    g = estimate_ground_z(surface.astype(np.float32), spec, config=GroundConfig(tile_m=3.5))
    assert g.shape == (40, 40)
    assert np.abs(g - surface).max() < 0.05


def test_checks():
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        estimate_ground_z(np.zeros((3, 3), np.float32), SPEC)
    with pytest.raises(ValueError, match="method"):
        GroundConfig(method="plane")
    with pytest.raises(ValueError, match="percentile"):
        GroundConfig(percentile=150)
