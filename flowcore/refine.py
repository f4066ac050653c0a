"""Test-time refinement of the network's flow by the teacher's rules (issue 16, ``docs/model.md``
"Object refinement").

The network's flow is good on the static world and blurred on movers (its moving-cell EPE
on twin 08 is 1.5x the teacher's). After the rigid fit, the same rules that make the
teacher's labels (:func:`flowcore.teacher.flow.teacher_flow`, :data:`flowcore.teacher.SEARCH_LABELS`)
are run with the network's flow in the place of DIS:

- occupied cells the ego motion explains take the fitted ego flow exactly;
- the tall cells whose network flow leaves the ego flow by more than 1.5 cells (and that
  the ego motion leaves unexplained) are clustered; each cluster, grown by 3 cells and by
  the small object it lies on, gets the one translation that best explains its heights in
  the other grid (:func:`flowcore.teacher.register.register_cluster`), when that
  translation is clear;
- every other cell (empty, doubted, an unclear cluster) keeps the network's flow.

Nothing here is learned or reads ground truth; the network supplies the candidates and the
ego motion, the registration the movers' translations. Pure numpy, (H, W) grids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# the modes of FlowPipeline.refine; "objects" is what the shipped pipeline runs
REFINE_MODES = ("none", "objects")
DEFAULT_REFINE = "objects"


@dataclass(frozen=True)
class RefinedFlow:
    """flow: (2, H, W) float32 cells (d_col, d_row) at frame-1 cells; moving: (H, W) bool,
    the cells a registered mover holds; n_objects: movers registered."""

    flow: np.ndarray
    moving: np.ndarray
    n_objects: int


def check_refine_mode(mode: str) -> str:
    if mode not in REFINE_MODES:
        raise ValueError(f"refine {mode!r}: choose one of {', '.join(REFINE_MODES)}")
    return mode


def refine_objects(
    image_1_u8: np.ndarray,
    image_2_u8: np.ndarray,
    flow_fw_cells: np.ndarray,
    flow_bw_cells: np.ndarray,
    ego_flow_cells: np.ndarray,
) -> RefinedFlow:
    """The network's forward flow refined (module docstring).

    Args:
        image_1_u8, image_2_u8: (H, W) uint8 max-height images of both grids
            (:func:`flowcore.eval.baselines.layer_image_u8`), 0 = empty.
        flow_fw_cells: (2, H, W) the network's f_{2<-1} at frame-1 cells.
        flow_bw_cells: (2, H, W) its f_{1<-2} at frame-2 cells (read only by the teacher's
            "fb" evidence; the search labels use the warp evidence).
        ego_flow_cells: (2, H, W) the fitted rigid motion's flow at frame-1 cells.
    """
    from flowcore.teacher import SEARCH_LABELS, teacher_flow

    fw = np.asarray(flow_fw_cells, dtype=np.float32)
    lab = teacher_flow(
        image_1_u8, image_2_u8, np.asarray(ego_flow_cells, np.float32), fw,
        np.asarray(flow_bw_cells, np.float32), SEARCH_LABELS,
    )  # fmt: skip
    decided = (lab.confidence > 0) | lab.moving
    flow = np.where(decided[None], lab.flow, fw).astype(np.float32)
    return RefinedFlow(flow, lab.moving, int(lab.n_movers))
