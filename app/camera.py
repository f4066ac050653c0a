"""Camera views of a frame pair (paper Sec. IV) for the page, the REST API and the viewer.

Frame i's camera views are the pair (i-1, i), as the grid views are (frame 0 has none):

- ``image``: frame i's left colour image (``image_2``, (H, W, 3) uint8), the current frame
  as the grid layers show frame i's grid;
- ``optical_flow``: flow_2_from_1 (2, H, W) in pixels at frame i-1's pixels, coloured by
  :func:`flowcore.viz.flow_to_rgb` (hue = direction, value = magnitude) with ONE fixed
  scale for every camera frame, :data:`CAMERA_FLOW_FULL_SCALE_PX` px at full value (as the
  figures of docs/camera.md);
- ``reference_mask``: the 8-point reference mask m_ref in [0, 1] of that flow (white = 1 =
  on its epipolar line) at frame i-1's pixels, :mod:`flowcore.camera.static_mask`;
- ``motion_mask``: the static mask, the pixels the camera odometry takes as the static
  world (white = static, black = moving or unweighted): weighted pixels (finite
  ground-truth flow; for DIS and the network the forward-backward consistent ones inside
  the image) where the mask is >= 0.5. For ``gt`` and ``dis`` the mask is m_ref (the
  geometric pipeline); for ``model`` it is the LEARNED motion mask of the camera backend
  (:func:`flowcore.camera.network.backend_motion` on the frontend's flow and its m_ref),
  as :mod:`flowcore.eval.camera_runner` uses it.

The flow (``?flow=``) is the camera network's frontend (``model``: the server's camera
network, :attr:`app.state.AppState.camera_network`; the default when one is loaded, a
:class:`~flowcore.errors.FlowvizError`, 422, when none is), OpenCV DIS (``dis``, the
default without a camera network) or the twin's ground truth (``gt``; a FlowvizError, 422,
elsewhere). One :class:`CameraEntry` per (sequence, frame, flow) is kept in an LRU cache of
its own (:class:`app.cache.LruCache`; camera views do not depend on the grid model or the
loss weights, so they survive a finetune, and the camera network never changes while the
server runs); the image costs only frame i's image, the other views the pair's flow and
masks, computed once per entry under the entry's lock (never the state's; the camera
network runs under the state's compute gate, one network at a time). On the twin an image
not yet cached is rendered (~230 ms at 621 x 188), DIS both ways takes ~50 ms, the masks
~30 ms, the network (width 0.5) both ways ~150 ms and its backend ~30 ms on one core.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from app.analysis_queue import AnalysisQueue
from app.cache import LruCache
from app.config import CacheLimits
from app.results import Renderings, result_nbytes
from app.state import AppState, NoPair
from flowcore.camera.flows import CameraPairFlow, camera_pair_flow
from flowcore.camera.pair import camera_gt_of
from flowcore.camera.static_mask import learned_static_mask, static_mask
from flowcore.errors import FlowvizError
from flowcore.viz import encode_png, flow_to_rgb, mask_to_rgb

CAMERA_VIEWS: tuple[str, ...] = ("image", "optical_flow", "reference_mask", "motion_mask")
CameraFlow = Literal["model", "dis", "gt"]
CAMERA_FLOW_FULL_SCALE_PX = 40.0
CAMERA_CACHE = CacheLimits(max_entries=16, max_mb=128.0)  # an entry is ~4-6 MB at 621 x 188


NO_CAMERA_NETWORK = (
    "camera flow 'model': this server has no camera network (none was loaded when it "
    "started; docs/app.md, Camera views); use flow 'dis' or 'gt'"
)


class NoCamera(LookupError):
    """The sequence has no camera images (or no camera calibration)."""


@dataclass(frozen=True)
class CameraKey:
    seq: str
    index: int
    flow: str


@dataclass(frozen=True, eq=False)
class CameraPairArrays:
    """One pair's flow and masks, all at frame i-1's pixels (H, W of the images).

    flow: (2, H, W) float32 px; weights: (H, W) float32; reference: (H, W) float32 m_ref;
    static: (H, W) bool (the ``motion_mask`` view); motion: (H, W) float32 the backend's
    learned mask in (0, 1) (1 = static) for the ``model`` flow, else None.
    """

    flow: np.ndarray
    weights: np.ndarray
    reference: np.ndarray
    static: np.ndarray
    source: str
    motion: np.ndarray | None = None

    def pair_flow(self) -> CameraPairFlow:
        return CameraPairFlow(self.flow, self.weights, self.source)


@dataclass
class CameraEntry(Renderings):
    key: CameraKey
    arrays: CameraPairArrays | None = field(default=None)

    def nbytes(self) -> int:
        return self.rendered_nbytes() + (0 if self.arrays is None else result_nbytes(self.arrays))


class CameraStore:
    """Camera views of cached pairs (module docstring). Thread-safe."""

    def __init__(self, state: AppState, limits: CacheLimits = CAMERA_CACHE):
        self._state = state
        self._lock = threading.Lock()
        self._cache: LruCache[CameraEntry] = LruCache(limits, CameraEntry.nbytes)
        self._has_camera: dict[str, bool] = {}
        # the camera pairs' flows and the twin's images are made on one worker at a lower
        # OS priority (app.analysis_queue): while playing, the grid network of the next
        # frames keeps the cores, and no request holds the compute gate for a camera flow
        self._worker = AnalysisQueue(
            capacity=1, name="camera", throttled=lambda: state.current.playing
        )

    @property
    def state(self) -> AppState:
        return self._state

    @property
    def has_network(self) -> bool:
        """Whether the server has a camera network (the flow ``model``)."""
        return self._state.camera_network is not None

    @property
    def flow_sources(self) -> tuple[str, ...]:
        """The camera flows this server can compute, the default first: model (with a
        camera network), dis, gt (the twin only)."""
        return ("model", "dis", "gt") if self.has_network else ("dis", "gt")

    @property
    def default_flow(self) -> str:
        """model with a camera network, else dis."""
        return self.flow_sources[0]

    def flows(self, seq: str) -> list[str]:
        """The camera flows of ``seq``'s views, the default first ([] without images)."""
        if not self.has_camera(seq):
            return []
        has_gt = hasattr(self._state.sequence(seq), "camera_gt")
        return [f for f in self.flow_sources if f != "gt" or has_gt]

    def has_camera(self, seq: str) -> bool:
        """Whether ``seq``'s frames come with a camera image and its calibration (frame 0
        decides; nothing is rendered)."""
        with self._lock:
            hit = self._has_camera.get(seq)
        if hit is None:
            f = self._state.frame(seq, 0)
            hit = (
                f.P2 is not None
                and f.T_cam2_from_lidar is not None
                and (f.image is not None or f.image_source is not None)
            )
            with self._lock:
                self._has_camera[seq] = hit
        return hit

    def entry(self, seq: str, index: int, flow: str | None = None) -> CameraEntry:
        """The entry of frame ``index`` (pair (index-1, index)) with ``flow`` (None: the
        default); raises UnknownSequence, FrameOutOfRange, NoPair (frame 0), NoCamera or
        FlowvizError (flow model without a camera network)."""
        self._state.check_frame(seq, index)
        if index == 0:
            raise NoPair(
                f"frame 0 of sequence {seq!r} has no previous frame; camera views start at frame 1"
            )
        if not self.has_camera(seq):
            raise NoCamera(f"sequence {seq!r} has no camera images (image_2 and P2)")
        flow = self.default_flow if flow is None else flow
        if flow == "model" and not self.has_network:
            raise FlowvizError(NO_CAMERA_NETWORK)
        key = CameraKey(seq, index, flow)
        with self._lock:
            hit = self._cache.get(key)
            if hit is None:
                hit = CameraEntry(key=key)
                self._cache.put(key, hit)
        return hit

    def rendered(self, entry: CameraEntry, name: str, make):
        """Memoise a rendering on an entry, keeping the cache's byte count right."""
        value, new = entry.memo(name, make)
        if new:
            with self._lock:
                self._cache.resize(entry.key)
        return value

    def arrays(self, entry: CameraEntry) -> CameraPairArrays:
        """The pair's flow and masks, computed once (FlowvizError: gt flow off the twin, a
        flow no epipolar geometry fits)."""
        with entry.lock:
            if entry.arrays is None:
                entry.arrays = self._worker.call(lambda: self._compute(entry.key))
                new = True
            else:
                new = False
        if new:
            with self._lock:
                self._cache.resize(entry.key)
        return entry.arrays

    def _compute(self, key: CameraKey) -> CameraPairArrays:
        st = self._state
        f1, f2 = st.frame(key.seq, key.index - 1), st.frame(key.seq, key.index)
        pair = (f1.index, f2.index)
        if key.flow == "model":
            return self._compute_model(f1.image_2, f2.image_2, pair)
        gt = camera_gt_of(st.sequence(key.seq), f1.index) if key.flow == "gt" else None
        images = (None, None) if key.flow == "gt" else (f1.image_2, f2.image_2)
        flow = camera_pair_flow(key.flow, *images, gt, pair=pair)
        mask = static_mask(flow)
        return CameraPairArrays(flow.flow, flow.weights, mask.reference, mask.static, flow.source)

    def _compute_model(self, image_1, image_2, pair: tuple[int, int]) -> CameraPairArrays:
        """The frontend's flow, its m_ref and the backend's learned mask (module docstring)."""
        net = self._state.camera_network
        if net is None:
            raise FlowvizError(NO_CAMERA_NETWORK)
        flow = camera_pair_flow("model", image_1, image_2, None, pair=pair, network=net)
        learned = learned_static_mask(net, image_1, image_2, flow)
        ref = learned.geometric.reference
        return CameraPairArrays(
            flow.flow, flow.weights, ref, learned.static, "model", learned.reference
        )

    def view_rgb(self, seq: str, index: int, view: str, *, flow: str | None = None) -> np.ndarray:
        """(H, W, 3) uint8 of one camera view (a member of :data:`CAMERA_VIEWS`); ``flow``
        None: the default."""
        if view not in CAMERA_VIEWS:
            raise ValueError(f"unknown camera view {view!r}")
        entry = self.entry(seq, index, flow)
        return self.rendered(entry, f"rgb:{view}", lambda: self._render(entry, view))

    def view_png(self, seq: str, index: int, view: str, *, flow: str | None = None) -> bytes:
        entry = self.entry(seq, index, flow)
        return self.rendered(
            entry,
            f"png:{view}",
            lambda: encode_png(self.view_rgb(seq, index, view, flow=entry.key.flow)),
        )

    def _render(self, entry: CameraEntry, view: str) -> np.ndarray:
        if view == "image":
            frame = self._state.frame(entry.key.seq, entry.key.index)
            image = self._worker.call(lambda: frame.image_2)  # the twin renders it once
            if image is None:
                raise NoCamera(f"frame {entry.key.index} of {entry.key.seq!r} has no camera image")
            return np.array(image, dtype=np.uint8, copy=True)  # memo makes it read-only
        a = self.arrays(entry)
        if view == "optical_flow":
            return flow_to_rgb(a.flow, full_scale_cells=CAMERA_FLOW_FULL_SCALE_PX)
        if view == "reference_mask":
            return mask_to_rgb(a.reference)
        return mask_to_rgb(a.static.astype(np.float32))

    def clear(self) -> None:
        with self._lock:
            self._cache.clear()

    def close(self) -> None:
        """Stop the worker (after the computation it runs)."""
        self._worker.close()
