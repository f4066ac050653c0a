"""The viewer's Camera tab: frame i's camera views (:mod:`app.camera`) beside the grid views.

Off by default ("Show camera views"): the views of a pair cost its images (rendered on
the twin, ~230 ms a frame the first time), DIS and the masks, which a viewer that only
looks at the grid should not pay for every frame it plays. When on, every redraw shows
the current frame's ``image``, ``optical_flow``, ``reference_mask`` and ``motion_mask``
with the chosen flow, shrunk to :data:`CAMERA_THUMB_WIDTH` px wide (memoised on the
camera entry, as the page's PNGs are); frame 0, a sequence without camera images or
``gt`` flow off the twin leave the images hidden and say why. The flows offered are the
server's (:attr:`app.camera.CameraStore.flow_sources`): ``model`` (the camera network,
then the default; its motion mask is the backend's learned one) only when the server has
a camera network, ``dis`` (the default without one) and ``gt``.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from app.camera import CAMERA_FLOW_FULL_SCALE_PX, CAMERA_VIEWS, CameraStore, NoCamera
from app.state import NoPair
from flowcore.errors import FlowvizError

CAMERA_THUMB_WIDTH = 320
CAPTIONS = {
    "image": "image (frame i)",
    "optical_flow": f"optical flow (frame i-1 -> i, rim {CAMERA_FLOW_FULL_SCALE_PX:g} px)",
    "reference_mask": "reference mask (white = on its epipolar line)",
    "motion_mask": "static mask (white = static; the line below says which mask)",
}


def camera_thumbnail(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> CAMERA_THUMB_WIDTH px wide, aspect kept (area averaging)."""
    h, w = rgb.shape[:2]
    size = (CAMERA_THUMB_WIDTH, max(1, round(h * CAMERA_THUMB_WIDTH / w)))
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)


def motion_mask_source(flow: str) -> str:
    """What the ``motion_mask`` view of ``flow`` thresholds at 0.5."""
    return "the camera backend's learned mask" if flow == "model" else "m_ref"


class CameraPanel:
    def __init__(
        self, gui, *, on_change: Callable[[], None], flows: tuple[str, ...] = ("dis", "gt")
    ):
        """``flows``: the server's camera flows, the default first."""
        self.enabled = gui.add_checkbox("Show camera views", False)
        self.flow = gui.add_dropdown("Camera flow", flows, initial_value=flows[0])
        self.info = gui.add_markdown("*tick the box to show the current frame's camera views*")
        blank = np.zeros((97, CAMERA_THUMB_WIDTH, 3), np.uint8)
        self.images = {
            v: gui.add_image(blank, label=CAPTIONS[v], format="jpeg", visible=False)
            for v in CAMERA_VIEWS
        }
        self._shown: dict[str, np.ndarray] = {}
        for handle in (self.enabled, self.flow):
            handle.on_update(lambda _: on_change())

    def _hide(self, why: str) -> None:
        self.info.content = why
        for handle in self.images.values():
            handle.visible = False

    def update(self, store: CameraStore, seq: str, frame: int) -> None:
        """Show frame ``frame``'s camera views (or why not)."""
        if not self.enabled.value:
            self._hide("*tick the box to show the current frame's camera views*")
            return
        flow = str(self.flow.value)
        try:
            entry = store.entry(seq, frame, flow)
            thumbs = {}
            for view in CAMERA_VIEWS:
                thumbs[view] = store.rendered(
                    entry,
                    f"thumb:{view}",
                    lambda v=view: camera_thumbnail(store.view_rgb(seq, frame, v, flow=flow)),
                )
        except (NoPair, NoCamera, FlowvizError) as exc:
            self._hide(f"**camera views not shown:** {exc}")
            return
        for view, handle in self.images.items():
            if self._shown.get(view) is not thumbs[view]:  # memoised: same object, same pixels
                handle.image = thumbs[view]
                self._shown[view] = thumbs[view]
            handle.visible = True
        self.info.content = (
            f"pair ({frame - 1}, {frame}) · flow **{flow}** · static mask: "
            f"{motion_mask_source(flow)} >= 0.5"
        )
