"""The extraction as plain JSON-ready dicts (the CLI's output and the app's response).

Motions are given as R (2 x 2), t (m) and yaw (deg) of p2 = R p1 + t from frame 1's lidar
frame to frame 2's, and, for the moving levels, relative to the ego motion (inv(T_0) T_k,
in frame 1's lidar frame). Scores are null off the twin.
"""

from __future__ import annotations

import math

import numpy as np

from flowcore.extract.evaluate import LevelScore
from flowcore.extract.recursive import Extraction
from flowcore.extract.render import level_colour_hex
from flowcore.grid.spec import GridSpec


def extraction_record(
    extraction: Extraction,
    scores: list[LevelScore] | None,
    spec: GridSpec,
    *,
    mask_paths: list[str] | None = None,
) -> dict:
    """JSON-ready ``levels`` (each: motion, mask, cell counts, residual, colour, scores)
    and the early-stop record; ``mask`` is ``mask_paths[k]`` (None when not given)."""
    ego = extraction[0]
    levels = []
    for k, lvl in enumerate(extraction):
        rel = lvl.relative_to(ego)
        s = None if scores is None else scores[k]
        levels.append(
            {
                "level": lvl.index,
                "motion": {
                    "frame": "lidar of frame 1 -> lidar of frame 2 (p2 = R p1 + t)",
                    "R": json_floats(lvl.R),
                    "t_m": json_floats(lvl.t_m),
                    "yaw_deg": json_float(lvl.yaw_deg),
                    "relative_to_ego": None
                    if lvl.index == 0
                    else {
                        "t_m": json_floats(rel[:2, 2]),
                        "yaw_deg": json_float(np.degrees(np.arctan2(rel[1, 0], rel[0, 0]))),
                    },
                },
                "mask": None if mask_paths is None else mask_paths[k],
                "n_cells": lvl.n_cells,
                "n_inliers": lvl.n_inliers,
                "n_candidate_cells": lvl.n_candidate_cells,
                "mean_residual_cells": json_float(lvl.mean_residual_cells),
                "mean_residual_m": json_float(lvl.mean_residual_cells * spec.cell_m),
                "colour": level_colour_hex(lvl.index),
                "gt_iou": None if s is None else s.gt_iou,
                "gt_instance": None if s is None else s.gt_instance,
                "gt_moving": None if s is None else s.gt_moving,
                "t_err_m": None if s is None else s.t_err_m,
                "yaw_err_deg": None if s is None else s.yaw_err_deg,
                "centroid_err_m": None if s is None else s.centroid_err_m,
                "gt_static_fraction": None if s is None else s.static_fraction,
            }
        )
    return {
        "levels": levels,
        "stopped_early": extraction.stopped_early,
        "stop_reason": extraction.stop_reason,
        "n_weighted_cells": extraction.n_weighted_cells,
        "n_unexplained_cells": extraction.n_unexplained_cells,
    }


def json_floats(a) -> list:
    """1-D -> list of floats, 2-D -> list of lists; NaN / inf -> None."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1:
        return [json_float(v) for v in arr]
    return [json_floats(row) for row in arr]


def json_float(v) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None
