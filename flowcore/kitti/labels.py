"""KITTI tracking labels (``label_02/NNNN.txt``): one object per line, 17 fields.

``frame track_id type truncated occluded alpha left top right bottom h w l x y z rotation_y``
with an 18th ``score`` in result files. Locations are the bottom-face centre of the box in
rectified camera 0 (x right, y down, z forward), m; rotation_y is about camera y, rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowcore.errors import DataFormatError
from flowcore.kitti._textio import atomic_write_lines, fmt, numbered_lines, parse_floats, parse_int

# Tracking spells "Person"; the object benchmark "Person_sitting". Both are accepted.
KITTI_CLASSES = (
    "Car",
    "Van",
    "Truck",
    "Pedestrian",
    "Person_sitting",
    "Person",
    "Cyclist",
    "Tram",
    "Misc",
    "DontCare",
)
_CLASS_SET = frozenset(KITTI_CLASSES)


@dataclass(frozen=True)
class TrackingLabels:
    """K labelled objects of one sequence.

    Attributes:
        frame: (K,) int64 frame index.
        track_id: (K,) int64, -1 for DontCare.
        type: (K,) object array of class names (:data:`KITTI_CLASSES`).
        truncated: (K,) float64 (tracking: 0, 1, 2; -1 for DontCare).
        occluded: (K,) int64 (0 visible .. 3 unknown; -1 for DontCare).
        alpha: (K,) float64 observation angle, rad.
        bbox: (K, 4) float64 left, top, right, bottom in image 2, px.
        hwl: (K, 3) float64 height, width, length, m.
        xyz_cam: (K, 3) float64 bottom-face centre in rectified camera 0, m.
        rotation_y: (K,) float64 heading about camera y, rad.
        score: (K,) float64 detection score, or None when the file has no score column.
    """

    frame: np.ndarray
    track_id: np.ndarray
    type: np.ndarray
    truncated: np.ndarray
    occluded: np.ndarray
    alpha: np.ndarray
    bbox: np.ndarray
    hwl: np.ndarray
    xyz_cam: np.ndarray
    rotation_y: np.ndarray
    score: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = len(self.frame)
        shapes = {"bbox": (k, 4), "hwl": (k, 3), "xyz_cam": (k, 3)}
        for name in _FIELDS:
            want = shapes.get(name, (k,))
            if np.shape(getattr(self, name)) != want:
                raise ValueError(
                    f"TrackingLabels.{name} has shape {np.shape(getattr(self, name))}, expected {want}"
                )
        if self.score is not None and np.shape(self.score) != (k,):
            raise ValueError(
                f"TrackingLabels.score has shape {np.shape(self.score)}, expected {(k,)}"
            )

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, keep: np.ndarray) -> TrackingLabels:
        """The labels at a boolean mask or index array ``keep``."""
        return TrackingLabels(
            *(getattr(self, f)[keep] for f in _FIELDS),
            score=None if self.score is None else self.score[keep],
        )

    def for_frame(self, index: int) -> TrackingLabels:
        """The labels of frame ``index`` (possibly none)."""
        return self.select(self.frame == index)

    @staticmethod
    def concat(parts: list[TrackingLabels]) -> TrackingLabels:
        """Labels of several frames in one object (e.g. one per frame from the twin)."""
        if not parts:
            return empty_labels()
        with_score = parts[0].score is not None
        if any((p.score is not None) != with_score for p in parts):
            raise ValueError("cannot concatenate labels with and without scores")
        return TrackingLabels(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS),
            score=np.concatenate([p.score for p in parts]) if with_score else None,
        )


_FIELDS = (
    "frame",
    "track_id",
    "type",
    "truncated",
    "occluded",
    "alpha",
    "bbox",
    "hwl",
    "xyz_cam",
    "rotation_y",
)


def empty_labels() -> TrackingLabels:
    """No labels (a sequence without objects)."""
    return _from_columns([], [], [], [], [], np.zeros((0, 12)), None)


def _from_columns(frame, track_id, cls, truncated, occluded, nums, score) -> TrackingLabels:
    nums = np.asarray(nums, dtype=np.float64).reshape(-1, 12)
    return TrackingLabels(
        frame=np.asarray(frame, dtype=np.int64),
        track_id=np.asarray(track_id, dtype=np.int64),
        type=np.array(list(cls), dtype=object),
        truncated=np.asarray(truncated, dtype=np.float64),
        occluded=np.asarray(occluded, dtype=np.int64),
        alpha=nums[:, 0].copy(),
        bbox=nums[:, 1:5].copy(),
        hwl=nums[:, 5:8].copy(),
        xyz_cam=nums[:, 8:11].copy(),
        rotation_y=nums[:, 11].copy(),
        score=None if score is None else np.asarray(score, dtype=np.float64),
    )


def read_tracking_labels(path: str | Path) -> TrackingLabels:
    """Read a KITTI tracking label (or result) file; an empty file gives no labels.

    Raises:
        DataFormatError: naming the line, for a field count other than 17 (18 with a score,
            the same on every line), a non-number, or an unknown class name.
    """
    p = Path(path)
    frame, track_id, cls, truncated, occluded, nums, score = [], [], [], [], [], [], []
    nfields = None
    for line, tok in numbered_lines(p):
        if len(tok) not in (17, 18):
            raise DataFormatError(
                p, f"expected 17 fields (18 with a score), got {len(tok)}", line=line
            )
        if nfields is None:
            nfields = len(tok)
        elif len(tok) != nfields:
            raise DataFormatError(
                p, f"expected {nfields} fields like the first line, got {len(tok)}", line=line
            )
        if tok[2] not in _CLASS_SET:
            raise DataFormatError(
                p,
                f"unknown class {tok[2]!r} (KITTI classes: {', '.join(KITTI_CLASSES)})",
                line=line,
            )
        f = parse_int(tok[0], p, line, what="frame")
        if f < 0:
            raise DataFormatError(p, f"frame {f} is negative", line=line)
        frame.append(f)
        track_id.append(parse_int(tok[1], p, line, what="track id"))
        cls.append(tok[2])
        truncated.extend(parse_floats(tok[3:4], p, line, what="truncated"))
        occluded.append(parse_int(tok[4], p, line, what="occluded"))
        nums.append(parse_floats(tok[5:17], p, line, what="label"))
        score.extend(parse_floats(tok[17:], p, line, what="score"))
    return _from_columns(
        frame, track_id, cls, truncated, occluded, nums, score if nfields == 18 else None
    )


def _fmt_count(x: float) -> str:
    # truncated/occluded are integers in tracking files and some readers parse them with %d
    return str(int(x)) if float(x).is_integer() else fmt(x)


def write_tracking_labels(path: str | Path, labels: TrackingLabels) -> Path:
    """Write labels in the KITTI tracking format (17 fields, 18 with scores), atomically.

    Raises:
        ValueError: an unknown class name or a non-finite number.
    """
    unknown = sorted({str(c) for c in labels.type} - _CLASS_SET)
    if unknown:
        raise ValueError(
            f"unknown class names {unknown} (KITTI classes: {', '.join(KITTI_CLASSES)})"
        )
    nums = np.column_stack(
        [labels.alpha, labels.bbox, labels.hwl, labels.xyz_cam, labels.rotation_y]
    )
    if not np.isfinite(nums).all() or not np.isfinite(labels.truncated).all():
        raise ValueError("labels contain NaN or infinite values")
    lines = []
    for i in range(len(labels)):
        fields = [
            str(int(labels.frame[i])),
            str(int(labels.track_id[i])),
            str(labels.type[i]),
            _fmt_count(labels.truncated[i]),
            str(int(labels.occluded[i])),
            *(fmt(v) for v in nums[i]),
        ]
        if labels.score is not None:
            fields.append(fmt(labels.score[i]))
        lines.append(" ".join(fields))
    return atomic_write_lines(path, lines)
