"""The synthetic KITTI twin as a :class:`~flowcore.frame.Sequence`, and its writer.

``TwinSequence("09")`` is twin 09 (seed 0): its poses, calibration, times and labels are
analytic and written when it is opened; a scan and its ground truth are generated the first
time a frame is asked for, written to the cache (``cache_dir()/twin/09-seed0/``, KITTI
odometry layout) and read back from there afterwards (see :mod:`flowcore.sim.cache` for
how a half-written cache is detected). :func:`write_sequence` writes the first N frames of
a twin, of a twin along a KITTI poses file, or of a KITTI tracking replay, for
``flowviz simulate``.

Camera images (``image_2``, :mod:`flowcore.sim.camera`) come the same way: a twin's
:meth:`TwinSequence.image` renders frame i's image and camera ground truth the first time
it is asked for (``Frame.image_2`` calls it), at the sequence's ``camera_scale``, whose
projections ``calib.txt`` holds; a lidar-only user never renders one.
:func:`write_sequence` writes them only when given a ``camera_scale``.
"""

from __future__ import annotations

import sys
import threading
from functools import partial
from pathlib import Path

import numpy as np

from flowcore.conventions import FRAME_DT_S, invert_se3
from flowcore.errors import FlowvizError
from flowcore.frame import Boxes, CameraGT, Frame, FrameGT, LazyBoxes, LazyFrameGT, Sequence
from flowcore.kitti.calib import write_odometry_calib
from flowcore.kitti.labels import write_tracking_labels
from flowcore.kitti.poses import write_poses
from flowcore.kitti.times import write_times
from flowcore.paths import cache_dir
from flowcore.sim import build, recorded
from flowcore.sim.cache import (
    GENERATOR_VERSION,
    TwinLayout,
    clear_camera_frames,
    clear_frames,
    read_camera_frame,
    read_manifest,
    read_scan,
    read_truth,
    write_camera_frame,
    write_frame,
    write_manifest,
)
from flowcore.sim.camera import DEFAULT_CAMERA_SCALE, CameraConfig, render_camera, scaled_calib
from flowcore.sim.labels import labels_for
from flowcore.sim.parallel import render_frames
from flowcore.sim.scenario import Scenario


def make_scenario(
    seq_id: str | int,
    seed: int = 0,
    *,
    poses_path: str | Path | None = None,
    replay: tuple[str | Path, str] | None = None,
) -> Scenario:
    """The scenario of a twin: procedural, along ``poses_path``, or replaying ``(root, tracking_seq)``."""
    if poses_path is not None and replay is not None:
        raise FlowvizError("give either a poses file or a tracking replay, not both")
    if poses_path is not None:
        return recorded.from_poses(seq_id, poses_path, seed)
    if replay is not None:
        root, tracking_seq = replay
        return recorded.from_tracking(seq_id, root, tracking_seq, seed)
    return build.procedural(seq_id, seed)


def write_sequence_files(
    layout: TwinLayout, scenario: Scenario, n_frames: int, camera: CameraConfig | None = None
) -> None:
    """Poses, calibration, times and labels of frames ``[0, n_frames)``, then the manifest.

    With ``camera``, ``calib.txt`` holds the projections of its images and the labels' 2D
    boxes are in its pixels; without, KITTI's full-size calibration.
    """
    T_world_from_cam0 = scenario.T_world_from_lidar[:n_frames] @ invert_se3(
        scenario.calib.T_cam0_from_lidar
    )
    write_poses(layout.poses, T_world_from_cam0)
    if camera is None:
        calib, labels = scenario.calib, labels_for(scenario, n_frames)
    else:
        calib = scaled_calib(scenario.calib, camera.scale)
        labels = labels_for(scenario, n_frames, P2=calib.P2, image_size_wh=camera.size_wh)
    write_odometry_calib(layout.calib, calib)
    write_times(layout.times, np.arange(n_frames) * FRAME_DT_S)
    write_tracking_labels(layout.labels, labels)
    write_manifest(layout, _manifest(scenario, n_frames, camera))


def _manifest(scenario: Scenario, n_frames: int, camera: CameraConfig | None = None) -> dict:
    out = {
        "version": GENERATOR_VERSION,
        "seq": scenario.name,
        "seed": scenario.seed,
        "source": scenario.source,
        "n_frames": n_frames,
    }
    if camera is not None:
        out["camera"] = camera.key()
    return out


class TwinSequence(Sequence):
    """Twin ``seq_id`` (00-21) with ``seed``, generated lazily.

    Args:
        root: folder of the KITTI layout (default ``cache_dir()/twin/<NN>-seed<S>``).
        camera_scale: scale of the camera images against KITTI's 1241 x 376 (default 0.5:
            621 x 188); ``calib.txt`` and :attr:`calib` hold the projections of that scale.
            Images are rendered only when asked for (:meth:`image`, ``Frame.image_2``).

    Raises:
        SequenceNotFoundError: ``seq_id`` is not 00-21.
        ValueError: ``camera_scale`` outside (0, 1].
    """

    def __init__(
        self,
        seq_id: str | int,
        *,
        seed: int = 0,
        root: str | Path | None = None,
        camera_scale: float = DEFAULT_CAMERA_SCALE,
    ):
        name, _ = build.parse_seq_id(seq_id)
        self.name, self.seed = name, int(seed)
        self.camera = CameraConfig(scale=camera_scale)
        self.root = (
            Path(root) if root is not None else cache_dir() / "twin" / f"{name}-seed{self.seed}"
        )
        self.scenario = build.procedural(name, self.seed)
        self.layout = TwinLayout(self.root, name)
        self.calib = scaled_calib(self.scenario.calib, self.camera.scale)
        self._poses = self.scenario.T_world_from_lidar
        manifest = _manifest(self.scenario, len(self), self.camera)
        old = read_manifest(self.layout)
        if old != manifest or not self._files_present():
            if not isinstance(old, dict) or old.get("camera") != manifest["camera"]:
                clear_camera_frames(self.layout)  # images of another scale: never mixed
            write_sequence_files(self.layout, self.scenario, len(self), self.camera)
        self._locks: dict[object, threading.Lock] = {}
        self._locks_guard = threading.Lock()

    def _files_present(self) -> bool:
        return all(
            p.is_file()
            for p in (self.layout.poses, self.layout.calib, self.layout.times, self.layout.labels)
        )

    def __len__(self) -> int:
        return len(self.scenario)

    def poses(self) -> np.ndarray:
        """(T, 4, 4) T_world_from_lidar, world = camera 0 of frame 0."""
        return self._poses.copy()

    def boxes(self, index: int) -> Boxes:
        """Boxes of the agents near the ego in the lidar frame of frame ``index``."""
        return self.scenario.boxes(self._check_index(index))

    def frame(self, index: int) -> Frame:
        i = self._check_index(index)
        gt: FrameGT | None = None
        with self._lock(i):
            points = read_scan(self.layout, i)
            if points is None:
                points, gt = self.scenario.render(i)
                write_frame(self.layout, i, points, gt)
        if gt is None:  # read from the cache when a metric first asks for it
            gt = LazyFrameGT(partial(self._truth, i, len(points)))
        return Frame(
            index=i,
            points_lidar=points,
            T_world_from_lidar=self._poses[i].copy(),
            boxes=LazyBoxes(partial(self.scenario.boxes, i)),  # made when first read
            timestamp_s=i * FRAME_DT_S,
            P2=self.calib.P2.copy(),
            T_cam2_from_lidar=self.calib.T_cam2_from_lidar,
            gt=gt,
            image_source=partial(self.image, i),
        )

    def _truth(self, i: int, n_points: int) -> FrameGT:
        """Frame ``i``'s cached ground truth of its ``n_points`` points; rendered and
        written again where it is damaged or stale (the render is deterministic: the scan
        already read is the same)."""
        with self._lock(i):
            gt = read_truth(self.layout, i, n_points)
            if gt is None:
                points, gt = self.scenario.render(i)
                write_frame(self.layout, i, points, gt)
                if len(points) != n_points:
                    raise RuntimeError(
                        f"twin {self.name} frame {i}: the render gave {len(points)} points, "
                        f"the cached scan {n_points}"
                    )
        return gt

    def camera_frame(self, index: int) -> tuple[np.ndarray, CameraGT]:
        """(H, W, 3) uint8 RGB ``image_2`` of frame ``index`` and its per-pixel ground truth,
        rendered on first use and cached like the scans (:mod:`flowcore.sim.camera`)."""
        i = self._check_index(index)
        key = self.camera.key()
        with self._lock(("camera", i)):
            got = read_camera_frame(self.layout, i, key, self.camera.size_wh)
            if got is None:
                got = render_camera(self.scenario, i, self.camera)
                write_camera_frame(self.layout, i, *got, key)
        return got

    def image(self, index: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB ``image_2`` of frame ``index`` (see :meth:`camera_frame`)."""
        return self.camera_frame(index)[0]

    def camera_gt(self, index: int) -> CameraGT:
        """Per-pixel ground truth of frame ``index``'s image (see :meth:`camera_frame`)."""
        return self.camera_frame(index)[1]

    def _lock(self, i: object) -> threading.Lock:
        with self._locks_guard:
            return self._locks.setdefault(i, threading.Lock())


def open_twin(
    seq_id: str | int, seed: int = 0, camera_scale: float = DEFAULT_CAMERA_SCALE
) -> TwinSequence:
    """Twin ``seq_id`` in the default cache."""
    return TwinSequence(seq_id, seed=seed, camera_scale=camera_scale)


def write_sequence(
    seq_id: str | int,
    out_dir: str | Path,
    n_frames: int,
    seed: int = 0,
    poses_path: str | Path | None = None,
    replay: tuple[str | Path, str] | None = None,
    progress: bool = True,
    workers: int | None = None,
    camera_scale: float | None = None,
) -> Path:
    """Write the first ``n_frames`` of a twin in KITTI odometry layout with ground truth.

    The last written frame's ``points_next_lidar`` is NaN: its next pose is not written,
    and so is its camera flow.

    Args:
        out_dir: the root of the layout (``out_dir/sequences/NN``, ``out_dir/poses/NN.txt``).
        poses_path: lay the twin along this KITTI poses file.
        replay: ``(tracking_root, "NNNN")`` to replay a KITTI tracking sequence.
        progress: a tqdm bar on stderr.
        workers: processes rendering frames (default: one per core; see
            :mod:`flowcore.sim.parallel`). The files do not depend on it.
        camera_scale: also write ``image_2/NNNNNN.png`` and ``gt/camera_NNNNNN.npz`` at
            this scale (0 < s <= 1 of 1241 x 376); ``calib.txt`` then holds the projections
            of that scale. None (the default): no images, full-size calibration.

    Raises:
        FlowvizError: a bad sequence id, a missing poses file, ``n_frames`` out of range,
            a camera scale outside (0, 1].
    """
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames <= 0:
        raise FlowvizError(f"number of frames must be a positive integer, got {n_frames!r}")
    camera = None
    if camera_scale is not None:
        try:
            camera = CameraConfig(scale=camera_scale)
        except ValueError as exc:
            raise FlowvizError(str(exc)) from None
    scenario = make_scenario(seq_id, seed, poses_path=poses_path, replay=replay)
    if n_frames > len(scenario):
        raise FlowvizError(
            f"twin {scenario.name} ({scenario.source}) has {len(scenario)} frames, asked for {n_frames}"
        )
    layout = TwinLayout(Path(out_dir), scenario.name)
    clear_frames(layout)
    write_sequence_files(layout, scenario, int(n_frames), camera)
    from tqdm import tqdm

    bar = tqdm(
        total=int(n_frames),
        desc=f"twin {scenario.name}",
        unit="scan",
        file=sys.stderr,
        disable=not progress,
    )
    render_frames(
        scenario,
        layout,
        range(int(n_frames)),
        last_index=int(n_frames) - 1,
        workers=workers,
        on_done=lambda i: bar.update(1),
        camera=camera,
    )
    bar.close()
    return layout.root
