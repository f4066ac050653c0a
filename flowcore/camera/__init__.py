"""The camera pipeline of the paper (Sec. IV); see docs/camera_pipeline.md.

- :mod:`~flowcore.camera.frontend`, :mod:`~flowcore.camera.census`: FlowNetC on RGB and
  UnFlow's losses (census, forward-backward occlusion, second-order smoothness) over a
  flow pyramid, plus the paper's optional motion term.
- :mod:`~flowcore.camera.geometry`: E, F of a motion, epipolar error, the motion flow
  (the flow endpoint projected onto its epipolar line), the five motion parameters.
- :mod:`~flowcore.camera.fundamental`: the 8-point F of a flow and the reference mask.
- :mod:`~flowcore.camera.motion`: the motion-consistency term and the mask regulariser.
- :mod:`~flowcore.camera.backend`: the backend network (encoder + FC -> 5 parameters,
  motion-mask head).
- :mod:`~flowcore.camera.odometry`: five-point odometry, reference scale, camera <-> lidar.
- :mod:`~flowcore.camera.extract`, :mod:`~flowcore.camera.evaluate`: the recursive
  extraction on the geometric level and its scores against the twin.
- :mod:`~flowcore.camera.flows`, :mod:`~flowcore.camera.truth`: ground-truth and DIS
  flows, ground-truth motions.

- :mod:`~flowcore.camera.train_config`, :mod:`~flowcore.camera.train_data`,
  :mod:`~flowcore.camera.train`: the camera training (``flowviz train --config
  camera_cpu``); :mod:`~flowcore.camera.network`: its checkpoints, the shipped
  ``camera.pt`` and inference.

Pure numpy / torch / OpenCV: no web imports.
"""

from flowcore.camera.backend import BackendConfig, BackendOutput, MotionBackend, build_backend
from flowcore.camera.census import census_distance, census_term, census_transform, soft_hamming
from flowcore.camera.evaluate import CameraLevelScore, score_camera_levels
from flowcore.camera.extract import (
    CameraExtractConfig,
    CameraExtraction,
    CameraExtractionLevel,
    extract_camera_motions,
)
from flowcore.camera.flows import CameraPairFlow, dis_camera_flow, gt_camera_flow
from flowcore.camera.frontend import (
    CameraLossConfig,
    CameraLossResult,
    CameraMotionInputs,
    analyse_camera_pair,
    build_camera_frontend,
    camera_frontend_loss,
    image_to_tensor,
)
from flowcore.camera.fundamental import (
    REFERENCE_SCALE_PX,
    FundamentalFit,
    fit_fundamental,
    flow_correspondences,
    reference_mask,
)
from flowcore.camera.geometry import (
    epipolar_error,
    epipolar_motion_flow,
    epipolar_residual,
    essential_from_motion,
    fundamental_from_motion,
    motion_from_params,
    params_from_motion,
)
from flowcore.camera.motion import (
    backward_fundamental,
    motion_consistency_loss,
    motion_consistency_term,
    reference_regulariser,
)
from flowcore.camera.odometry import (
    CameraOdometry,
    EssentialFit,
    camera_motion_from_lidar,
    direction_error_deg,
    five_point_motion,
    lidar_motion_from_camera,
    odometry_from_flow,
    reference_translation_norm,
    rotation_error_deg,
    scaled_transform,
)

__all__ = [
    "REFERENCE_SCALE_PX",
    "BackendConfig",
    "BackendOutput",
    "CameraExtractConfig",
    "CameraExtraction",
    "CameraExtractionLevel",
    "CameraLevelScore",
    "CameraLossConfig",
    "CameraLossResult",
    "CameraMotionInputs",
    "CameraOdometry",
    "CameraPairFlow",
    "EssentialFit",
    "FundamentalFit",
    "MotionBackend",
    "analyse_camera_pair",
    "backward_fundamental",
    "build_backend",
    "build_camera_frontend",
    "camera_frontend_loss",
    "camera_motion_from_lidar",
    "census_distance",
    "census_term",
    "census_transform",
    "direction_error_deg",
    "dis_camera_flow",
    "epipolar_error",
    "epipolar_motion_flow",
    "epipolar_residual",
    "essential_from_motion",
    "extract_camera_motions",
    "fit_fundamental",
    "five_point_motion",
    "flow_correspondences",
    "fundamental_from_motion",
    "gt_camera_flow",
    "image_to_tensor",
    "lidar_motion_from_camera",
    "motion_consistency_loss",
    "motion_consistency_term",
    "motion_from_params",
    "odometry_from_flow",
    "params_from_motion",
    "reference_mask",
    "reference_regulariser",
    "reference_translation_norm",
    "rotation_error_deg",
    "scaled_transform",
    "score_camera_levels",
    "soft_hamming",
]
