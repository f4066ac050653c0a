"""Colours of the extraction's levels, for PNGs (CLI, app) and the 3D viewer.

Level 0 (the static world) is light grey, weighted cells no level explains dark grey,
empty cells black, and every moving level has its own saturated colour (a qualitative
palette, cycled beyond its length), so the objects stand out against the background.
"""

from __future__ import annotations

import numpy as np

from flowcore.extract.recursive import Extraction
from flowcore.grid.spec import GridSpec

LEVEL_0_RGB = (170, 170, 170)
UNEXPLAINED_RGB = (70, 70, 70)
EMPTY_RGB = (0, 0, 0)
# levels 1, 2, ...: red, green, blue, orange, purple, cyan, magenta, yellow
LEVEL_COLOURS: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75),
    (60, 180, 75),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (255, 225, 25),
)


def level_rgb(index: int) -> tuple[int, int, int]:
    """RGB of level ``index`` (0 = static world)."""
    if index < 0:
        raise ValueError(f"level index must be >= 0, got {index}")
    return LEVEL_0_RGB if index == 0 else LEVEL_COLOURS[(index - 1) % len(LEVEL_COLOURS)]


def level_colour_hex(index: int) -> str:
    """``#rrggbb`` of level ``index``."""
    return "#{:02x}{:02x}{:02x}".format(*level_rgb(index))


def level_palette(n_levels: int) -> np.ndarray:
    """(n_levels + 2, 3) uint8 lookup: row k + 2 = level k, row 1 = unexplained, row 0 =
    empty; index it with ``level_map + 2`` after setting unexplained cells to -1 and empty
    ones to -2 (what :func:`levels_to_rgb` does)."""
    rows = [EMPTY_RGB, UNEXPLAINED_RGB] + [level_rgb(k) for k in range(n_levels)]
    return np.asarray(rows, dtype=np.uint8)


def levels_to_rgb(extraction: Extraction) -> np.ndarray:
    """(H, W, 3) uint8 image of the levels (row 0 = forward edge of the grid)."""
    lab = extraction.level_map().astype(np.int64)
    lab[(lab < 0) & ~extraction.weighted] = -2
    return level_palette(len(extraction))[lab + 2]


def level_map_in_frame_2(extraction: Extraction, spec: GridSpec) -> np.ndarray:
    """(H, W) int16 level of each cell of FRAME 2's grid, -1 where none.

    Each level's cells are moved by the level's own motion (centre p1 -> R p1 + t) into
    frame 2's grid, so the static world and every object land where frame 2 sees them
    (the viewer draws frame 2's scan). Cells are splatted to the nearest cell; a later
    level wins a collision, so objects stay visible over the background.
    """
    if extraction.shape != spec.shape:
        raise ValueError(f"levels {extraction.shape} and grid {spec.shape} differ")
    out = np.full(spec.shape, -1, np.int16)
    for lvl in extraction:
        rows, cols = np.nonzero(lvl.mask)
        p1 = spec.colrow_to_xy(np.stack([cols, rows], axis=1).astype(np.float64))
        r2, c2, inside = spec.xy_to_index(p1 @ lvl.R.T + lvl.t_m)
        out[r2[inside], c2[inside]] = lvl.index
    return out


def level_map_to_rgb(level_map: np.ndarray, n_levels: int) -> np.ndarray:
    """(H, W) level indices (-1 = none, shown black) -> (H, W, 3) uint8 in the levels'
    colours."""
    lab = np.asarray(level_map).astype(np.int64)
    lab = np.where(lab < 0, -2, lab)
    return level_palette(n_levels)[lab + 2]


def mask_to_png_gray(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool -> (H, W) uint8, 255 in the mask, 0 elsewhere."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W), got {m.shape}")
    return np.where(m, 255, 0).astype(np.uint8)
