"""The shadow layer against heights worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import LIDAR_HEIGHT_M
from flowcore.grid import GridConfig, GridSpec, GroundConfig, ShadowConfig, compute_grid
from flowcore.grid.shadow import cast_shadows

FLAT = GridConfig(ground=GroundConfig(method="flat"))
SPEC = GridSpec()
H = LIDAR_HEIGHT_M


def _wall(x_m: float, half_width_m: float = 1.5, top_m: float = 0.3) -> np.ndarray:
    """A wall facing the sensor at x = x_m, from the ground (z = -1.73) up to z = top_m."""
    y = np.arange(-half_width_m, half_width_m, 0.01)
    z = np.arange(-H, top_m, 0.05)
    yy, zz = np.meshgrid(y, z)
    n = yy.size
    return np.stack([np.full(n, x_m), yy.ravel(), zz.ravel(), np.full(n, 0.5)], 1).astype(
        np.float32
    )


def _cell_at(x: float, y: float) -> tuple[int, int]:
    r, c, _ = SPEC.xy_to_index(np.array([[x, y]]))
    return int(r[0]), int(c[0])


def test_wall_shadow_in_front_by_hand_and_unobserved_behind():
    grid = compute_grid(_wall(10.0), SPEC, config=FLAT)
    shadow, observed = grid.layer("shadow_height"), grid.observed
    # In front, the lowest ray of every sector goes to the wall's foot (z = -1.73 at 10 m):
    # over a cell at range r it is at z = -1.73 r / 10, i.e. 1.73 (1 - r / 10) above ground.
    for x in (1.5, 3.0, 5.0, 8.0, 9.5):
        r, c = _cell_at(x, 0.0)
        cx, cy = SPEC.colrow_to_xy(np.array([[c, r]], float))[0]
        rng = np.hypot(cx, cy)
        assert observed[r, c]
        assert shadow[r, c] == pytest.approx(H * (1 - rng / 10.0), abs=2e-3)
    # behind the wall no ray arrives: unobserved, encoded 0
    for x in (10.5, 12.0, 20.0, 29.0):
        r, c = _cell_at(x, 0.0)
        assert not observed[r, c]
        assert shadow[r, c] == 0.0
    # outside the wall's angular span nothing was seen either
    r, c = _cell_at(5.0, 5.0)
    assert not observed[r, c]
    r, c = _cell_at(-5.0, 0.0)
    assert not observed[r, c]


def test_the_wall_cell_itself_is_observed_near_ground_level():
    grid = compute_grid(_wall(10.0), SPEC, config=FLAT)
    r, c = _cell_at(10.0, 0.0)
    assert grid.observed[r, c]
    assert grid.layer("shadow_height")[r, c] < 0.05
    assert grid.layer("count")[r, c] > 0


def test_lowest_of_two_walls_rays_in_front_and_between():
    # A 0.5 m wall at 8 m and a 3 m wall at 20 m. The sensor (1.73 m up) sees the far wall's
    # foot over the low wall: that ray is at 1.73 (1 - 8/20) = 1.04 m above ground at 8 m.
    # In front of the low wall the lowest ray goes to the low wall's foot,
    # 1.73 (1 - r/8); between the walls the lowest ray is the far wall's foot, 1.73 (1 - r/20).
    pts = np.concatenate([_wall(8.0, top_m=-H + 0.5), _wall(20.0, top_m=1.27)])
    grid = compute_grid(pts, SPEC, config=FLAT)
    shadow, observed = grid.layer("shadow_height"), grid.observed
    for x, wall_m in ((3.0, 8.0), (6.0, 8.0), (9.0, 20.0), (12.0, 20.0), (18.0, 20.0)):
        r, c = _cell_at(x, 0.0)
        rng = np.hypot(*SPEC.colrow_to_xy(np.array([[c, r]], float))[0])
        assert observed[r, c]
        assert shadow[r, c] == pytest.approx(H * (1 - rng / wall_m), abs=3e-3)
    r, c = _cell_at(25.0, 0.0)
    assert not observed[r, c]


def test_a_parked_car_casts_a_shadow_on_the_road_behind_it():
    from flowcore.bench.grid import synthetic_street_scans

    scan = synthetic_street_scans(1)[0]  # car at x = 8 m, y = 5.5 m (4.2 x 1.8 x 1.5 m)
    grid = compute_grid(scan, SPEC, config=FLAT)
    shadow = grid.layer("shadow_height")
    # along the ray through the car's centre, 3 m beyond its far side
    d = np.array([8.0, 5.5]) / np.hypot(8.0, 5.5)
    behind = np.hypot(10.1, 6.4) + 3.0
    r, c = _cell_at(*(d * behind))
    assert grid.observed[r, c]  # rays over the car roof reach the building front
    assert shadow[r, c] > 0.5
    # the same range across the street, where nothing is parked: seen down to the road
    r2, c2 = _cell_at(d[0] * behind, -d[1] * behind + 1.0)
    assert shadow[r2, c2] < 0.3


def test_points_outside_the_grid_still_shade_cells_inside():
    grid = compute_grid(_wall(45.0), SPEC, config=FLAT)
    assert grid.layer("count").sum() == 0
    r, c = _cell_at(20.0, 0.0)
    assert grid.observed[r, c]
    assert grid.layer("shadow_height")[r, c] == pytest.approx(H * (1 - 20.0 / 45.0), abs=0.01)


def test_cast_shadows_checks_shapes_and_uses_out():
    z = np.zeros(3, np.float32)
    ground = np.full(SPEC.shape, -H, np.float32)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        cast_shadows(z, z, np.zeros(4, np.float32), ground, SPEC)
    with pytest.raises(ValueError, match=r"\(5, 5\)"):
        cast_shadows(z, z, z, np.zeros((5, 5), np.float32), SPEC)
    out = np.full(SPEC.shape, 7.0, np.float32)
    pts = _wall(10.0)
    height, observed = cast_shadows(pts[:, 0], pts[:, 1], pts[:, 2], ground, SPEC, out=out)
    assert height is out and observed.any() and (out[~observed] == 0).all()


def test_sector_count_changes_resolution_not_the_answer():
    coarse = GridConfig(ground=GroundConfig(method="flat"), shadow=ShadowConfig(azimuth_bins=600))
    a = compute_grid(_wall(10.0), SPEC, config=FLAT)
    b = compute_grid(_wall(10.0), SPEC, config=coarse)
    r, c = _cell_at(5.0, 0.0)
    assert a.layer("shadow_height")[r, c] == pytest.approx(b.layer("shadow_height")[r, c], abs=1e-3)


def test_a_single_ray_observes_every_cell_it_crosses_and_little_else():
    # one return 20.3 m away; near the sensor a cell spans many 0.3 deg sectors, so the
    # lookup must cover all sectors of the cell, not only the one of its centre
    p = np.array([[17.0, 11.1, -H, 0.5]], np.float32)
    grid = compute_grid(p, SPEC, config=FLAT)
    s = np.linspace(1.05, np.hypot(17.0, 11.1) - 0.2, 20000) / np.hypot(17.0, 11.1)
    r, c, _ = SPEC.xy_to_index(s[:, None] * p[:, :2].astype(np.float64))
    crossed = np.zeros(SPEC.shape, bool)
    crossed[r, c] = True
    assert grid.observed[crossed].all()
    # heights on the crossed cells: the ray's, 1.73 (1 - range / 20.27) at each centre
    centres = SPEC.cell_centres_xy()[crossed]
    expected = H * (1 - np.hypot(centres[:, 0], centres[:, 1]) / np.hypot(17.0, 11.1))
    np.testing.assert_allclose(grid.layer("shadow_height")[crossed], expected, atol=0.02)
    # observed cells lie along the ray: within a cell diagonal plus one sector of the line
    rr, cc = np.nonzero(grid.observed)
    xy = SPEC.colrow_to_xy(np.stack([cc, rr], 1).astype(float))
    d = np.array([17.0, 11.1]) / np.hypot(17.0, 11.1)
    off_line = np.abs(xy[:, 0] * d[1] - xy[:, 1] * d[0])
    rng = xy @ d
    assert (off_line <= 0.15 * np.sqrt(2) + rng * 2 * np.pi / 1200).all()
    assert grid.observed.sum() < 3 * crossed.sum()
