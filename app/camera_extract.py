"""``POST /api/extract`` with ``modality: camera``: the recursive extraction of a camera pair.

The flow is the one of the pair's camera views (:mod:`app.camera`: the server's camera
network's frontend, DIS or the twin's ground truth, computed once per pair and flow
source), the extraction :func:`flowcore.camera.pair.extract_camera_pair` (five-point
levels, level 0 the ego motion, docs/camera_pipeline.md) with the thresholds of ``flowviz
extract --modality camera`` (:data:`flowcore.camera.extract.DEFAULT_THRESHOLD_PX`: 0.1 px
for gt, 1.0 px for dis and model). The record (JSON) and the levels PNG (on frame i-1's image pixels, level 0 grey,
each moving level its colour) are memoised on the camera entry by depth.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from app.camera import CameraStore
from flowcore.camera import CameraExtractConfig
from flowcore.camera.extract import DEFAULT_THRESHOLD_PX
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
            config = CameraExtractConfig(inlier_threshold_px=DEFAULT_THRESHOLD_PX[flow])
            pair = extract_camera_pair(f1, f2, arrays.pair_flow(), gt, depth=depth, config=config)
            record = {**pair.record(), "image": pair.image_record()}
            made["v"] = (record, encode_png(levels_to_rgb(pair.extraction)))
        return made["v"]

    name = f"extract:{depth}"
    raw = store.rendered(entry, f"{name}:json", lambda: json.dumps(compute()[0]).encode())
    png = store.rendered(entry, f"{name}:png", lambda: compute()[1])
    return CameraExtractionViews(json.loads(raw), png)
