"""The static pixels of a camera pair and its odometry: the paper's camera odometry (Sec. IV).

Per pair (frame 1 -> frame 2), with no trained backend (docs/camera_pipeline.md):

1. the 8-point fundamental matrix of the flow's weighted pixels and every pixel's epipolar
   error (:func:`flowcore.camera.fundamental.fit_fundamental`, RANSAC start, 8-point refits);
2. the reference mask m_ref = 1 - tanh((e / 1 px)^2)
   (:func:`flowcore.camera.fundamental.reference_mask`), defined on every pixel with a
   finite flow (0 elsewhere);
3. the static mask: weighted pixels with m_ref >= :data:`STATIC_THRESHOLD` (0.5, the
   threshold the reference-mask IoUs of docs/camera_pipeline.md use), 1 = static as
   DESIGN's masks. It is what the five-point fit sees and what the app's camera
   ``motion_mask`` view shows;
4. the five-point motion of the static pixels, its unit t scaled by the reference
   translation norm (:func:`flowcore.camera.odometry.odometry_from_flow`).

With the trained camera networks, :func:`learned_static_mask` replaces step 3: the
backend sees the images, the flow and m_ref, and its learned motion mask m picks the
static pixels (weighted pixels with m >= ``STATIC_THRESHOLD``): what the ``camera_model``
rows of ``flowviz eval --modality camera`` and the app's ``model`` camera views use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowcore.camera.flows import CameraPairFlow
from flowcore.camera.fundamental import REFERENCE_SCALE_PX, FundamentalFit, fit_fundamental
from flowcore.camera.fundamental import reference_mask as soft_reference_mask
from flowcore.camera.odometry import CameraOdometry, odometry_from_flow

STATIC_THRESHOLD = 0.5


@dataclass(frozen=True, eq=False)
class StaticMask:
    """Attributes:
    reference: (H, W) float32 m_ref in [0, 1] (1 = on its epipolar line, static).
    static: (H, W) bool, weighted pixels with m_ref >= ``STATIC_THRESHOLD``.
    fit: the 8-point fit (F, per-pixel epipolar error in px).
    """

    reference: np.ndarray
    static: np.ndarray
    fit: FundamentalFit


def static_mask(flow: CameraPairFlow, *, scale_px: float = REFERENCE_SCALE_PX) -> StaticMask:
    """Steps 1-3 of the module docstring for one pair's flow.

    Raises:
        DegenerateInputError: fewer than 8 weighted pixels, or no fundamental matrix.
    """
    weighted = np.asarray(flow.weights) > 0
    fit = fit_fundamental(flow.flow, weighted)
    ref = soft_reference_mask(fit.error_px, scale_px=scale_px).astype(np.float32)
    return StaticMask(ref, weighted & (ref >= STATIC_THRESHOLD), fit)


@dataclass(frozen=True, eq=False)
class LearnedStaticMask:
    """Attributes:
    reference: (H, W) float32 the backend's learned motion mask m in (0, 1) (1 = static),
        under StaticMask's name so that scores treat both masks alike.
    static: (H, W) bool, weighted pixels with m >= ``STATIC_THRESHOLD``.
    geometric: the 8-point :class:`StaticMask` whose m_ref the backend saw.
    backend: the backend's output (its regressed R, t_unit of the pair, batch of 1).
    """

    reference: np.ndarray
    static: np.ndarray
    geometric: StaticMask
    backend: object


def learned_static_mask(
    network, image_1: np.ndarray, image_2: np.ndarray, flow: CameraPairFlow
) -> LearnedStaticMask:
    """The static pixels of a pair by the camera backend (module docstring).

    Args:
        network: a :class:`flowcore.camera.network.CameraNetwork`.
        image_1, image_2: (H, W, 3) uint8; flow: the pair's (frontend) flow and weights.

    Raises:
        DegenerateInputError: no 8-point reference mask (as :func:`static_mask`).
    """
    from flowcore.camera.network import backend_motion

    geometric = static_mask(flow)
    out = backend_motion(network, image_1, image_2, flow.flow, geometric.reference)
    m = np.ascontiguousarray(out.motion_mask[0, 0].numpy(), dtype=np.float32)
    static = (np.asarray(flow.weights) > 0) & (m >= STATIC_THRESHOLD)
    return LearnedStaticMask(m, static, geometric, out)


def pair_odometry(
    flow: CameraPairFlow,
    K: np.ndarray,
    T_cam_from_lidar: np.ndarray,
    *,
    reference_norm_m: float,
    mask: StaticMask | None = None,
) -> tuple[StaticMask, CameraOdometry]:
    """The static mask of a pair (``mask`` if given) and the five-point odometry of its
    static pixels, |t| = ``reference_norm_m`` (m).

    Args:
        flow: the pair's flow (2, H, W) in pixels and its weights.
        K: (3, 3) intrinsics of the images; T_cam_from_lidar: (4, 4) camera 2 <- lidar.

    Returns:
        The mask and :class:`CameraOdometry` (T_cam_2_from_1 and T_lidar_2_from_1, 4 x 4).

    Raises:
        DegenerateInputError: no fundamental or essential matrix (e.g. the ego standing
            still: zero flow), too few static pixels.
    """
    mask = static_mask(flow) if mask is None else mask
    odo = odometry_from_flow(
        flow.flow, K, T_cam_from_lidar, reference_norm_m=reference_norm_m, static_mask=mask.static
    )
    return mask, odo
