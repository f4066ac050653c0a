"""KITTI tracking labels of a twin: every agent near the ego, every frame, in one pass."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flowcore.conventions import FRAME_DT_S
from flowcore.kitti.boxes import boxes_to_labels
from flowcore.kitti.labels import TrackingLabels
from flowcore.sim.rig import IMAGE_SIZE_WH
from flowcore.sim.scenario import Scenario


def labels_for(
    scenario: Scenario,
    n_frames: int,
    *,
    chunk: int = 128,
    P2: np.ndarray | None = None,
    image_size_wh: tuple[int, int] | None = None,
) -> TrackingLabels:
    """KITTI tracking labels of frames ``[0, n_frames)``: the boxes of :meth:`Scenario.boxes`.

    Agents are posed and boxed for a chunk of frames at once; ``boxes_to_labels`` runs once
    per chunk (the lidar-to-camera calibration is the same for every frame) and the frame
    column is set afterwards.

    Args:
        P2, image_size_wh: the camera the 2D boxes are in (default: the scenario's ``P2``
            and KITTI's 1241 x 376; a twin with scaled images passes their calibration).
    """
    P2 = scenario.calib.P2 if P2 is None else P2
    size = IMAGE_SIZE_WH if image_size_wh is None else image_size_wh
    parts = []
    for start in range(0, n_frames, chunk):
        frames = np.arange(start, min(n_frames, start + chunk))
        frame_of, boxes = scenario.boxes_of_frames(
            frames, scenario.agents.poses(frames * FRAME_DT_S)
        )
        if not len(boxes):
            continue
        lab = boxes_to_labels(0, boxes, scenario.calib.T_cam0_from_lidar, P2, size)
        parts.append(replace(lab, frame=frame_of.astype(np.int64)))
    return TrackingLabels.concat(parts)
