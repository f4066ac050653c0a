"""``POST /api/extract`` with ``modality: camera``: the recursive extraction of a camera pair.

The flow is the one of the pair's camera views (:mod:`app.camera`: the server's camera
network's frontend, DIS or the twin's ground truth, computed once per pair and flow
source), the extraction :func:`flowcore.camera.pair.extract_camera_pair` (five-point
levels, level 0 the ego motion, docs/camera_pipeline.md) with the adaptive settings of
``flowviz extract --modality camera`` (:data:`flowcore.camera.extract.ADAPTIVE_CAMERA`: MAD
thresholds and the lidar's depth at the pixels, docs/extract.md) for estimated flow, the
exact 0.1 px threshold for ground truth. The record (JSON) and the levels PNG (on frame i-1's image pixels, level 0 grey,
each moving level its colour) are memoised on the camera entry by depth.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from app.camera import CameraStore
from flowcore.bench.extract import MIN_GT_PIXELS, level_scores
from flowcore.camera import CameraExtractConfig
from flowcore.camera.extract import ADAPTIVE_CAMERA, DEFAULT_THRESHOLD_PX
from flowcore.camera.pair import camera_gt_of, extract_camera_pair
from flowcore.extract import levels_to_rgb
from flowcore.viz import encode_png


@dataclass(frozen=True)
class CameraExtractionViews:
    """record: :meth:`flowcore.camera.pair.CameraPairResult.record` plus ``image``
    (width, height, K, weights); png: the levels on frame i-1's pixels."""

    record: dict
    png: bytes


def camera_extraction(
    store: CameraStore, seq: str, frame: int, *, flow: str, depth: int
) -> CameraExtractionViews:
    """The extraction of the pair (frame-1, frame). Raises like
    :meth:`app.camera.CameraStore.entry` and FlowvizError (gt flow off the twin, model flow
    without a camera network, no motion fits the pixels)."""
    state = store.state
    entry = store.entry(seq, frame, flow)
    made: dict = {}

    def compute():
        if not made:
            arrays = store.arrays(entry)
            f1, f2 = state.frame(seq, frame - 1), state.frame(seq, frame)
            gt = camera_gt_of(state.sequence(seq), f1.index)  # scores on the twin
            # estimated flow: the adaptive settings with the lidar's depth, as `flowviz
            # bench extract` measures them (docs/extract.md: DIS 75.9 % recall on twin
            # 09); ground truth has no noise to adapt to: its exact 0.1 px threshold
            config = (
                CameraExtractConfig(inlier_threshold_px=DEFAULT_THRESHOLD_PX[flow])
                if flow == "gt"
                else ADAPTIVE_CAMERA
            )
            pair = extract_camera_pair(f1, f2, arrays.pair_flow(), gt, depth=depth, config=config)
            record = {**pair.record(), "image": pair.image_record()}
            if gt is not None:  # the levels against the twin's movers, as bench extract counts
                record["gt_scores"] = level_scores(
                    pair.extraction,
                    gt.instance_id,
                    gt.moving_mask == 0,
                    np.isfinite(np.asarray(gt.flow)).all(0),
                    min_gt=MIN_GT_PIXELS,
                )
            made["v"] = (record, encode_png(levels_to_rgb(pair.extraction)))
        return made["v"]

    name = f"extract:{depth}"
    raw = store.rendered(entry, f"{name}:json", lambda: json.dumps(compute()[0]).encode())
    png = store.rendered(entry, f"{name}:png", lambda: compute()[1])
    return CameraExtractionViews(json.loads(raw), png)
