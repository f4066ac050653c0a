"""Recursive moving-object extraction on grid maps (paper Sec. IV; see docs/extract.md).

``extract_motions(flow_cells, weights, spec, depth=K)`` -> :class:`Extraction`, a sequence
of :class:`ExtractionLevel` (level 0 = the ego motion, then one rigid motion and mask per
moving object); :func:`score_levels` compares them with the twin's ground truth. Pure
numpy / torch: no web imports.
"""

from flowcore.extract.config import ExtractConfig
from flowcore.extract.evaluate import LevelScore, gt_instance_motions, score_levels
from flowcore.extract.recursive import Extraction, ExtractionLevel, extract_motions
from flowcore.extract.render import LEVEL_COLOURS, level_colour_hex, levels_to_rgb

__all__ = [
    "LEVEL_COLOURS",
    "ExtractConfig",
    "Extraction",
    "ExtractionLevel",
    "LevelScore",
    "extract_motions",
    "gt_instance_motions",
    "level_colour_hex",
    "levels_to_rgb",
    "score_levels",
]
