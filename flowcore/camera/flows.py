"""Where a camera pair's optical flow comes from: the twin's ground truth or OpenCV DIS.

Every source gives a :class:`CameraPairFlow`: ``flow`` (2, H, W) float32 flow_2_from_1 in
pixels (du, dv) at frame-1 pixels and ``weights`` (H, W) float32, the pixels to explain.

- ``gt``: ``CameraGT.flow`` of frame 1 (exact for the surface point at each pixel
  centre); weights = pixels with a finite flow (all but the sequence's last frame and
  points behind the next camera). Occluded pixels keep their true flow and weight: the
  epipolar constraint holds for them too.
- ``dis``: OpenCV's DIS optical flow (Kroeger et al. 2016, preset MEDIUM) on the grey
  images, both directions; weights = UnFlow's forward-backward consistency mask
  (:func:`flowcore.losses.occlusion.occlusion_mask`, thresholds in pixels) times the
  border mask (x1 + f inside the image): DIS fills occlusions and the image border with
  smooth guesses that no motion explains.

- ``model``: the trained camera frontend (:mod:`flowcore.camera.network`; the shipped
  ``camera.pt`` unless a network is passed), both directions; weights as for ``dis``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from flowcore.errors import FlowvizError
from flowcore.frame import CameraGT
from flowcore.losses.occlusion import occlusion_mask
from flowcore.losses.warp import border_mask

CAMERA_FLOW_SOURCES: tuple[str, ...] = ("gt", "dis", "model")


@dataclass(frozen=True, eq=False)
class CameraPairFlow:
    """flow (2, H, W) float32 px; weights (H, W) float32; flow_bw (2, H, W) or None."""

    flow: np.ndarray
    weights: np.ndarray
    source: str
    flow_bw: np.ndarray | None = None


def gt_camera_flow(gt: CameraGT) -> CameraPairFlow:
    """The twin's flow of frame 1 (module docstring)."""
    flow = np.asarray(gt.flow, dtype=np.float32)
    return CameraPairFlow(flow, np.isfinite(flow).all(0).astype(np.float32), "gt")


def to_grey(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB (or (H, W) grey) -> (H, W) uint8 grey."""
    img = np.asarray(image)
    if img.ndim == 2:
        return img.astype(np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) RGB or (H, W), got {img.shape}")
    return cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2GRAY)


def dis_flow(image_1: np.ndarray, image_2: np.ndarray) -> np.ndarray:
    """(2, H, W) float32 DIS flow_2_from_1 in pixels: OpenCV's (H, W, 2) holds (du, dv)
    with i1(x) ~ i2(x + f), our channel order."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    f = dis.calc(to_grey(image_1), to_grey(image_2), None)
    return np.ascontiguousarray(f.transpose(2, 0, 1)).astype(np.float32)


def consistent_pair_flow(fw: np.ndarray, bw: np.ndarray, source: str) -> CameraPairFlow:
    """A pair's flows (2, H, W) px both ways, weighted by UnFlow's forward-backward
    consistency mask times the border mask (module docstring)."""
    tf, tb = torch.from_numpy(fw)[None], torch.from_numpy(bw)[None]
    w = (occlusion_mask(tf, tb) * border_mask(tf))[0, 0].numpy()
    return CameraPairFlow(fw, w.astype(np.float32), source, flow_bw=bw)


def dis_camera_flow(image_1: np.ndarray, image_2: np.ndarray) -> CameraPairFlow:
    """DIS in both directions and the consistency weights (module docstring)."""
    return consistent_pair_flow(dis_flow(image_1, image_2), dis_flow(image_2, image_1), "dis")


def model_camera_flow(image_1: np.ndarray, image_2: np.ndarray, network=None) -> CameraPairFlow:
    """The camera frontend's flow both ways and the consistency weights; ``network`` a
    :class:`flowcore.camera.network.CameraNetwork` (default: the shipped one)."""
    from flowcore.camera.network import load_default_camera_network, network_flows

    net = network if network is not None else load_default_camera_network()
    return consistent_pair_flow(*network_flows(net, image_1, image_2), "model")


def camera_pair_flow(
    source: str,
    image_1: np.ndarray | None,
    image_2: np.ndarray | None,
    gt: CameraGT | None,
    *,
    pair: tuple[int, int] | None = None,
    network=None,
) -> CameraPairFlow:
    """The flow of a pair from ``source``: "gt" takes ``gt`` (frame 1's camera ground
    truth), "dis" and "model" the two (H, W, 3) uint8 images ("model": ``network``, or
    the shipped camera network when None). ``pair`` (frame indices) names the
    frames in error messages.

    Raises:
        FlowvizError: unknown source, no camera ground truth for "gt" (only the twin has
            it), a missing image for "dis".
    """
    where = "" if pair is None else f"pair ({pair[0]}, {pair[1]}): "
    if source == "gt":
        if gt is None:
            raise FlowvizError(f"{where}gt flow needs camera ground truth, which only the twin has")
        return gt_camera_flow(gt)
    if source in ("dis", "model"):
        if image_1 is None or image_2 is None:
            raise FlowvizError(f"{where}no camera image (image_2) for the {source} flow")
        if source == "dis":
            return dis_camera_flow(image_1, image_2)
        return model_camera_flow(image_1, image_2, network)
    raise FlowvizError(f"camera flow source {source!r}: choose {', '.join(CAMERA_FLOW_SOURCES)}")
