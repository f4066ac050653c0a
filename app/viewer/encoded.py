"""Images encoded once and shown in viser image handles without encoding them again.

viser's ``image`` setters (GUI and scene images alike) encode the pixels and then assign
the handle's ``_format`` and ``_data`` properties, which is what sends the update. A frame
change shows the same views again and again (13 panel thumbnails and the ground texture),
so the viewer memoises each view's encoding on its pair result and assigns the bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class EncodedImage:
    """rgb: (H, W, 3) uint8, read-only (shared by every client, like the cache's arrays);
    jpeg: its JPEG bytes."""

    rgb: np.ndarray
    jpeg: bytes

    @property
    def nbytes(self) -> int:
        """What it holds, for the result cache's size."""
        return self.rgb.nbytes + len(self.jpeg)


def encode_jpeg(rgb: np.ndarray, *, quality: int) -> EncodedImage:
    """(H, W, 3) uint8 RGB -> :class:`EncodedImage` at JPEG ``quality`` (1-100)."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) RGB image, got shape {rgb.shape}")
    ok, data = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)]
    )
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    if rgb.flags.writeable:
        rgb = rgb.copy()
        rgb.flags.writeable = False
    return EncodedImage(rgb, data.tobytes())


def show_encoded(handle, image: EncodedImage) -> None:
    """Show ``image`` in a viser ``GuiImageHandle`` or scene ``ImageHandle`` from its bytes.

    The properties assigned are those viser's own setter assigns (viser 1.1, the locked
    version; ``tests/app/viewer/test_viewer_gui.py`` checks the handle's state), and only
    where they change: every assignment costs ~0.1 ms of viser's type-hint casting.
    """
    handle._image = image.rgb
    if handle._format != "jpeg":
        handle._format = "jpeg"
    handle._data = image.jpeg
