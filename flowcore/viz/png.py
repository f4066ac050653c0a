"""PNG bytes of an RGB or RGBA uint8 image (cv2.imencode; cv2 wants BGR order)."""

from __future__ import annotations

import cv2
import numpy as np


def encode_png(image: np.ndarray, *, compression: int = 1) -> bytes:
    """(H, W, 3) RGB or (H, W, 4) RGBA or (H, W) gray uint8 -> PNG bytes.

    ``compression`` is zlib's level 0-9; 1 is the default because it is several times
    faster than 9 on 400 x 400 maps and the app re-encodes on every uncached view. Every row
    takes PNG's "sub" filter: libpng's default tries all five filters on each row, which on
    the app's views took about twice as long for files within 20 % of the size.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 3:
        img = img[..., ::-1]
    elif img.ndim == 3 and img.shape[2] == 4:
        img = img[..., [2, 1, 0, 3]]
    elif img.ndim != 2:
        raise ValueError(f"expected (H, W), (H, W, 3) or (H, W, 4), got {img.shape}")
    ok, buf = cv2.imencode(
        ".png",
        np.ascontiguousarray(img),
        [
            cv2.IMWRITE_PNG_COMPRESSION, int(compression),
            cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB,
        ],
    )  # fmt: skip
    if not ok:
        raise ValueError(f"PNG encoding failed for an image of shape {img.shape}")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    """PNG bytes -> RGB(A) or gray uint8 array (the inverse of :func:`encode_png`)."""
    arr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise ValueError("not a decodable PNG")
    if arr.ndim == 3 and arr.shape[2] == 3:
        return arr[..., ::-1].copy()
    if arr.ndim == 3 and arr.shape[2] == 4:
        return arr[..., [2, 1, 0, 3]].copy()
    return arr
