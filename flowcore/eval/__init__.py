"""Metrics, as pure functions over arrays (I/O and CLI live in :mod:`flowcore.cli`).

- :mod:`.trajectory` pair motions -> poses, lidar poses -> KITTI camera poses
- :mod:`.alignment` Umeyama (1991) and scale alignment of trajectories
- :mod:`.odometry_metrics` KITTI devkit drift, ATE, RPE (``flowviz eval-odometry``)
- :mod:`.box_iou` rotated bird's-eye-view IoU
- :mod:`.propagation` boxes moved by flow, tracking IoU and its baselines
- :mod:`.flow_metrics` end-point error, outliers, moving-region IoU

Definitions and the choices behind them: ``docs/metrics.md``.
"""

from flowcore.eval.alignment import Similarity, align_poses, best_scale, umeyama
from flowcore.eval.box_iou import bev_iou, bev_iou_pairs, box_corners_bev
from flowcore.eval.flow_metrics import FlowErrors, endpoint_error_cells, flow_errors, moving_iou
from flowcore.eval.odometry_metrics import compute_odometry_metrics, match_frames
from flowcore.eval.propagation import (
    ego_motion_flow_cells,
    mean_flow_in_boxes,
    propagate_boxes,
    tracking_iou,
    zero_flow_cells,
)
from flowcore.eval.trajectory import (
    cam0_to_lidar_poses,
    chain_poses,
    lidar_to_cam0_poses,
    relative_motions,
    se2_to_se3,
)

__all__ = [
    "FlowErrors",
    "Similarity",
    "align_poses",
    "best_scale",
    "bev_iou",
    "bev_iou_pairs",
    "box_corners_bev",
    "cam0_to_lidar_poses",
    "chain_poses",
    "compute_odometry_metrics",
    "ego_motion_flow_cells",
    "endpoint_error_cells",
    "flow_errors",
    "lidar_to_cam0_poses",
    "match_frames",
    "mean_flow_in_boxes",
    "moving_iou",
    "propagate_boxes",
    "relative_motions",
    "se2_to_se3",
    "tracking_iou",
    "umeyama",
    "zero_flow_cells",
]
