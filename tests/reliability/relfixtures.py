"""Small, seeded KITTI roots for the bad-input catalogue, written with the project's writers.

No shared data: the odometry root copies the geometry of KITTI odometry 00-02 (a 1241 x 376
camera), the tracking root has a made-up but rigid calibration, three GPS/IMU lines and
one car label per frame.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from flowcore.conventions import se3_from_xyz_rpy
from flowcore.kitti.formats import (
    OdometryCalib,
    TrackingCalib,
    write_odometry_calib,
    write_poses,
    write_times,
    write_tracking_calib,
    write_velodyne_bin,
)

REPO = Path(__file__).resolve().parents[2]
K = np.array([[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
IMAGE_WH = (1241, 376)  # KITTI odometry 00-02
T_CAM0_FROM_LIDAR = np.array(
    [[0.0, -1, 0, -0.004], [0, 0, -1, -0.076], [1, 0, 0, -0.272], [0, 0, 0, 1]]
)


def P(tx_px: float) -> np.ndarray:
    return np.column_stack([K, [tx_px, 0, 0]])


ODOMETRY_CALIB = OdometryCalib(P(0), P(-386.1448), P(45.38225), P(-337.2877), T_CAM0_FROM_LIDAR)
TRACKING_CALIB = TrackingCalib(
    P(0),
    P(-386.1448),
    P(45.38225),
    P(-337.2877),
    R_rect=np.eye(3),
    T_cam_from_velo=T_CAM0_FROM_LIDAR,
    T_velo_from_imu=se3_from_xyz_rpy(-0.81, 0.32, -0.80, 0.0, 0.0, 0.0),
)
LABEL_LINE = "{f} 1 Car 0 0 -1.5 100 120 200 180 1.5 1.6 4.0 1.0 1.6 12.0 -1.6"


def scans(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(scale=10, size=(200 + i, 4)).astype(np.float32) for i in range(n)]


def write_png(path: Path, size_wh: tuple[int, int] = IMAGE_WH) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = size_wh
    Image.fromarray(np.full((h, w, 3), (40, 90, 200), np.uint8)).save(path)
    return path


def write_odometry(root: Path, seq: str = "09", *, n: int = 3, images: bool = False) -> Path:
    """``root/sequences/<seq>`` with n scans, calib, times, poses (and images); returns it."""
    d = root / "sequences" / seq
    for i, pts in enumerate(scans(n, seed=int(seq))):
        write_velodyne_bin(d / "velodyne" / f"{i:06d}.bin", pts)
        if images:
            write_png(d / "image_2" / f"{i:06d}.png")
    write_odometry_calib(d / "calib.txt", ODOMETRY_CALIB)
    write_times(d / "times.txt", np.arange(n) * 0.1)
    write_poses(
        root / "poses" / f"{seq}.txt",
        np.stack([se3_from_xyz_rpy(0, 0, 1.5 * i, 0, 0.02 * i, 0) for i in range(n)]),
    )
    return d


def write_tracking(root: Path, seq: str = "0000", *, n: int = 3, images: bool = False) -> Path:
    """``root/training`` with calib, n oxts lines, labels and scans of ``seq``; returns it."""
    base = root / "training"
    write_tracking_calib(base / "calib" / f"{seq}.txt", TRACKING_CALIB)
    (base / "oxts").mkdir(parents=True)
    lines = []
    for i in range(n):
        row = [49.011 + 1e-5 * i, 8.4237, 112.8, 0.01, 0.02, 0.5] + [0.0] * 24
        lines.append(" ".join(repr(v) for v in row))
    (base / "oxts" / f"{seq}.txt").write_text("\n".join(lines) + "\n")
    (base / "label_02").mkdir()
    (base / "label_02" / f"{seq}.txt").write_text(
        "".join(LABEL_LINE.format(f=i) + "\n" for i in range(n))
    )
    for i, pts in enumerate(scans(n)):
        write_velodyne_bin(base / "velodyne" / seq / f"{i:06d}.bin", pts)
        if images:
            write_png(base / "image_02" / seq / f"{i:06d}.png")
    return base


def pose_line(T: np.ndarray) -> str:
    return " ".join(f"{v:.9e}" for v in np.asarray(T)[:3].ravel())


# ------------------------------------------------------------------ running the CLI


def cli_env() -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    env.setdefault("FLOWVIZ_CACHE", str(Path.home() / ".cache" / "flowviz"))
    return env


def run_cli(*args: str, timeout: float = 120, prefix: tuple[str, ...] = ()):
    """``python -m flowcore.cli ARGS`` in a fresh process: (returncode, stdout, stderr)."""
    proc = subprocess.run(
        [*prefix, sys.executable, "-m", "flowcore.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=cli_env(),
        cwd=REPO,
    )
    return proc.returncode, proc.stdout, proc.stderr


# Dropping CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH makes root obey file modes, so the
# chmod 000 cases can run for real in a container that runs the tests as root.
UNPRIVILEGED = ("setpriv", "--bounding-set=-dac_override,-dac_read_search")


def can_deny_reads(tmp_path: Path) -> tuple[str, ...] | None:
    """The command prefix under which chmod 000 denies reads ((): none needed), or None."""
    probe = tmp_path / "probe.txt"
    probe.write_text("x")
    probe.chmod(0)
    try:
        if os.geteuid() != 0:
            return ()
        if shutil.which("setpriv") is None:
            return None
        if subprocess.run([*UNPRIVILEGED, "true"], capture_output=True).returncode != 0:
            return None  # setpriv may not drop capabilities here
        rc = subprocess.run([*UNPRIVILEGED, "cat", str(probe)], capture_output=True).returncode
        return UNPRIVILEGED if rc != 0 else None
    finally:
        probe.chmod(0o644)
