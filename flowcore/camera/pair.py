"""One camera pair end to end: flow, recursive extraction, scores (what ``flowviz extract
--modality camera`` and the examples run).

``camera_pair(seq, frame, source, depth=K)`` takes the app's frame convention: frame I is
the pair (I-1, I), the flow from frame I-1's image to frame I's. The scale of level 0
comes from the sequence's poses (:func:`flowcore.camera.odometry.reference_translation_norm`
of T_lidar_2_from_1; ground truth on the twin), "as the paper does".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.camera.evaluate import CameraLevelScore, score_camera_levels
from flowcore.camera.extract import CameraExtractConfig, CameraExtraction, extract_camera_motions
from flowcore.camera.flows import CameraPairFlow, camera_pair_flow
from flowcore.camera.odometry import reference_translation_norm
from flowcore.camera.report import camera_extraction_record
from flowcore.camera.truth import agent_camera_motions, ego_camera_motion, ego_lidar_motion
from flowcore.errors import FlowvizError
from flowcore.frame import CameraGT, Frame, Sequence


@dataclass(frozen=True, eq=False)
class CameraPairResult:
    """Attributes:
    frame_1, frame_2: the pair; K: (3, 3) intrinsics of the images.
    flow: the flow used; extraction: the levels; scores: per level (twin) or None.
    image_1: (H, W, 3) uint8 of frame 1 (for the overlay) or None.
    reference_norm_m: |t| of the camera motion under the poses; None for a sequence
        without poses (level 0 is then given with its unit translation only).
    """

    frame_1: Frame
    frame_2: Frame
    K: np.ndarray
    flow: CameraPairFlow
    extraction: CameraExtraction
    scores: list[CameraLevelScore] | None
    image_1: np.ndarray | None
    reference_norm_m: float | None

    def record(self) -> dict:
        return camera_extraction_record(
            self.extraction,
            self.scores,
            reference_norm_m=self.reference_norm_m,
            T_cam_from_lidar=self.frame_1.T_cam2_from_lidar,
        )

    def image_record(self) -> dict:
        h, w = self.extraction.shape
        return {
            "width": int(w),
            "height": int(h),
            "K": self.K.tolist(),
            "weights": "finite ground-truth flow"
            if self.flow.source == "gt"
            else f"forward-backward consistent {self.flow.source} flow inside the image",
            "scale_reference": "poses (ground truth on the twin)",
        }

    def overlay(self) -> np.ndarray:
        """(H, W, 3) uint8: image 1 with each moving level tinted in its colour and the
        unexplained weighted pixels darkened."""
        from flowcore.extract.render import level_rgb

        img = self.image_1.astype(np.float32)
        lab = self.extraction.level_map()
        out = img.copy()
        for lvl in self.extraction.levels[1:]:
            out[lab == lvl.index] = 0.4 * img[lab == lvl.index] + 0.6 * np.array(
                level_rgb(lvl.index)
            )
        out[(lab < 0) & self.extraction.weighted] *= 0.4
        return np.clip(out, 0, 255).astype(np.uint8)


def camera_gt_of(seq: Sequence, index: int) -> CameraGT | None:
    """Frame ``index``'s camera ground truth where the sequence has it (the twin), else None."""
    get = getattr(seq, "camera_gt", None)
    return None if get is None else get(index)


def camera_of(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) K of the images and (4, 4) T_cam2_from_lidar of a frame.

    Raises:
        FlowvizError: the frame has no camera calibration.
    """
    if frame.P2 is None or frame.T_cam2_from_lidar is None:
        raise FlowvizError(f"frame {frame.index}: no camera calibration (P2, T_cam2_from_lidar)")
    return np.asarray(frame.P2, dtype=np.float64)[:3, :3], frame.T_cam2_from_lidar


def camera_pair(
    seq: Sequence,
    frame: int,
    source: str,
    *,
    depth: int,
    config: CameraExtractConfig = CameraExtractConfig(),
    network=None,
) -> CameraPairResult:
    """Flow of the pair (frame - 1, frame) from ``source`` ("gt", "dis" or "model": the
    camera frontend ``network``, default the shipped one), its recursive extraction, and
    scores where the sequence has camera ground truth (the twin).

    Raises:
        FlowvizError: unknown source, no camera calibration or image, no ground truth for
            ``gt``.
    """
    f1, f2 = seq.frame(frame - 1), seq.frame(frame)
    camera_of(f1)  # no calibration: fail before rendering anything
    gt = camera_gt_of(seq, f1.index)
    image_1 = f1.image_2
    image_2 = f2.image_2 if source != "gt" else None
    flow = camera_pair_flow(
        source, image_1, image_2, gt, pair=(f1.index, f2.index), network=network
    )
    return extract_camera_pair(f1, f2, flow, gt, depth=depth, config=config, image_1=image_1)


def extract_camera_pair(
    frame_1: Frame,
    frame_2: Frame,
    flow: CameraPairFlow,
    gt: CameraGT | None,
    *,
    depth: int,
    config: CameraExtractConfig = CameraExtractConfig(),
    image_1: np.ndarray | None = None,
) -> CameraPairResult:
    """The recursive extraction of a pair's flow (2, H, W px at frame 1's pixels), scored
    against ``gt`` (frame 1's camera ground truth) when given; level 0's scale from the
    frames' poses.

    Raises:
        FlowvizError: no camera calibration. DegenerateInputError: no motion fits.
    """
    K, T_cam_from_lidar = camera_of(frame_1)
    depths = {}
    if config.use_scan_depth:
        from flowcore.camera.extract import pair_scan_depths

        depths = pair_scan_depths(frame_1, frame_2, K, flow.flow.shape[1:])
    extraction = extract_camera_motions(
        flow.flow, K, flow.weights, depth=depth, config=config, **depths
    )
    scores = None
    if gt is not None:
        scores = score_camera_levels(
            extraction,
            gt,
            ego_motion=ego_camera_motion(frame_1, frame_2),
            agent_motions=agent_camera_motions(frame_1.boxes, frame_2.boxes, T_cam_from_lidar),
        )
    norm = None
    if frame_1.T_world_from_lidar is not None and frame_2.T_world_from_lidar is not None:
        norm = reference_translation_norm(ego_lidar_motion(frame_1, frame_2), T_cam_from_lidar)
    return CameraPairResult(frame_1, frame_2, K, flow, extraction, scores, image_1, norm)
