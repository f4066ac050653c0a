"""Settings of the recursive moving-object extraction (paper Sec. IV, applied to grid maps).

Decisions (the paper gives no numbers for the grid variant; see docs/extract.md):

- Inlier threshold 0.5 cells (7.5 cm per frame at 0.15 m cells, 0.75 m/s relative speed at
  10 Hz) on the residual |R x1 + t - (x1 + f(x1))|. It sits below the motion mask's
  half-point (|r| ~ 0.74 cell, flowcore.losses.masks) so that a cell the loss already
  calls "moving" is no ego inlier, and above the sub-cell error of the rasterised ground
  truth (a cell's flow is the mean over its points, ~0.01 cell off a rigid motion).
  Estimated flows (DIS, the network) are noisier: raise it with ``inlier_threshold``.
- Cells, not metres, by default, for the same reason as r_motion (docs/losses.md): the
  flow's error is per cell. "metres" is available.
- min_cells 8: a pedestrian covers ~6-15 occupied cells; smaller outlier sets are noise.
- assign_blends on: a cell with points of a car and of the road shows the mean of both
  flows and fits neither motion; it goes to the motion it is nearer to, as the ground
  truth's majority vote assigns it (on twin 09 this lifts the cars' IoU from ~0.75).
- merge_gap_cells 2: lidar returns on one car leave gaps of a cell or two between its
  occupied cells at 20 m; gaps up to this size join one outlier component.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

ThresholdUnit = Literal["cells", "metres"]
ThresholdMode = Literal["fixed", "mad"]
Scheme = Literal["sequential", "multi"]


@dataclass(frozen=True)
class ExtractConfig:
    """Attributes:
    inlier_threshold: a cell is an inlier of a rigid motion when its residual is below
        this (in ``threshold_unit``).
    threshold_unit: "cells" (of the grid) or "metres".
    min_cells: smallest number of cells a level may have; fewer remaining outlier cells
        end the recursion.
    merge_gap_cells: outlier cells separated by at most this many empty cells belong to
        the same connected component (binary dilation by half of it, rounded up, then
        8-connected labelling).
    reweight_iters: refits of the soft reweighting (flowcore.losses.estimate_motion, the
        motion term's own ego-motion estimate) that seeds each level.
    refine_iters: at most this many hard-inlier refits after choosing a hypothesis.
    tile_cells_ego, tile_cells_object: side of the square tiles whose local rigid fits
        are the RANSAC-style hypotheses of level 0 and of each object component.
    ransac_samples: two-cell minimal samples (RANSAC hypotheses) per fit, drawn with
        ``seed`` (so a run is reproducible).
    seed: seed of those samples.
    assign_blends: a level k >= 1 also takes the cells of its component whose flow is a
        blend of its motion and an earlier level's, nearer to its own (cells holding
        points of the object and of the ground; flowcore.extract.recursive).
    threshold_mode: "fixed" (``inlier_threshold`` everywhere) or "mad": the threshold of
        every level is ``mad_k`` robust standard deviations (1.4826 MAD) of level 0's
        residual vectors, clipped to [``inlier_threshold``, ``threshold_ceil``]
        (flowcore.extract.adaptive; issue 20).
    mad_k: that multiple of the robust sigma.
    threshold_ceil: the largest adaptive threshold (in ``threshold_unit``).
    coherence: spatial coherence of the levels k >= 1 (flowcore.extract.adaptive.
        coherent_mask) and no level whose motion moves its cells by less than the
        threshold relative to level 0's motion (an ego-like fragment, not a mover).
    mover_margin: with ``coherence``, a level's motion must move its cells, on average,
        by more than ``mover_margin`` thresholds away from where level 0's motion puts
        them: static structures whose estimated flow is merely bad sit just above one
        threshold, movers several (chosen on twin 08, docs/extract.md).
    scheme: "sequential" (sequential RANSAC: one connected outlier component after the
        other, the paper's recursion) or "multi" (a Progressive-X-like multi-model fit
        of all ego outliers at once: a hypothesis pool, greedy selection by support and
        a final nearest-motion labelling; flowcore.extract.multimodel).
    """

    inlier_threshold: float = 0.5
    threshold_unit: ThresholdUnit = "cells"
    min_cells: int = 8
    merge_gap_cells: int = 2
    reweight_iters: int = 4
    refine_iters: int = 10
    tile_cells_ego: int = 64
    tile_cells_object: int = 16
    ransac_samples: int = 64
    seed: int = 0
    assign_blends: bool = True
    threshold_mode: ThresholdMode = "fixed"
    mad_k: float = 3.0
    threshold_ceil: float = 3.0
    coherence: bool = False
    mover_margin: float = 4.0
    scheme: Scheme = "sequential"

    def __post_init__(self) -> None:
        if not self.inlier_threshold > 0:
            raise ValueError(f"inlier_threshold must be > 0, got {self.inlier_threshold}")
        if self.threshold_unit not in ("cells", "metres"):
            raise ValueError(
                f"threshold_unit must be 'cells' or 'metres', got {self.threshold_unit!r}"
            )
        if self.threshold_mode not in ("fixed", "mad"):
            raise ValueError(
                f"threshold_mode must be 'fixed' or 'mad', got {self.threshold_mode!r}"
            )
        if self.scheme not in ("sequential", "multi"):
            raise ValueError(f"scheme must be 'sequential' or 'multi', got {self.scheme!r}")
        if not self.mad_k > 0:
            raise ValueError(f"mad_k must be > 0, got {self.mad_k}")
        if not self.threshold_ceil >= self.inlier_threshold:
            raise ValueError(
                f"threshold_ceil {self.threshold_ceil} must be >= inlier_threshold "
                f"{self.inlier_threshold}"
            )
        for name in ("min_cells", "tile_cells_ego", "tile_cells_object"):
            if getattr(self, name) < 3:
                raise ValueError(f"{name} must be >= 3, got {getattr(self, name)}")
        for name in ("merge_gap_cells", "reweight_iters", "refine_iters", "ransac_samples"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    def threshold_m(self, cell_m: float) -> float:
        """The (fixed, or the adaptive one's smallest) inlier threshold in metres for a
        grid of ``cell_m`` cells."""
        return self.inlier_threshold * self.unit_m(cell_m)

    def unit_m(self, cell_m: float) -> float:
        """Metres per unit of ``threshold_unit``."""
        return cell_m if self.threshold_unit == "cells" else 1.0


ADAPTIVE = ExtractConfig(threshold_mode="mad", coherence=True)
"""The adaptive extraction for estimated flows (issue 20, docs/extract.md): MAD
thresholds, spatial coherence, sequential RANSAC (chosen over "multi" by measurement on
twin 08)."""
