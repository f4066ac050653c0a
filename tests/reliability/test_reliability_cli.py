"""The bad-input catalogue at the command line: exit status 2, a one-line message naming the
file and the problem, never a traceback or a hang (docs/reliability.md).

Most cases call ``flowcore.cli.main`` in-process (an exception escaping it would be the
traceback); a few run ``python -m flowcore.cli`` / ``flowviz`` in a fresh process to check
the real exit status and stderr, the 10-million-point scan's time and memory, and the
chmod 000 files (under setpriv without the DAC capabilities when the tests run as root).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from relfixtures import (
    REPO,
    can_deny_reads,
    cli_env,
    pose_line,
    run_cli,
    write_odometry,
    write_tracking,
)

from flowcore.cli import main


def message_of(err: str, command: str) -> str:
    """The last ``flowviz COMMAND: ...`` message on stderr, to the end of its line.

    ``flowviz eval`` may leave a progress bar before it (on the same line, the bar having
    no newline) and redraw it after it: the message itself is still one line."""
    i = err.rfind(f"flowviz {command}: ")
    return err[i:].split("\n")[0].strip() if i >= 0 else ""


def check_refused(capsys, argv: list[str], path: Path, message: str) -> str:
    """``flowviz ARGV`` exits 2; the last stderr line names ``path`` and matches ``message``.
    Returns the whole stderr."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = message_of(err, argv[0])
    assert line.startswith(f"flowviz {argv[0]}: {path}"), line
    assert re.search(message, line), line
    return err


# ------------------------------------------------------------------ scans (gridmap)


def _scan(tmp_path: Path, data: bytes) -> Path:
    p = tmp_path / "000000.bin"
    p.write_bytes(data)
    return p


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"\0" * 17, "size 17 bytes is not a multiple of 16"),
        (b"\0" * 33, "size 33 bytes is not a multiple of 16"),
        (np.array([[1, 2, np.nan, 0.5]], np.float32).tobytes(), r"point 0 is not finite"),
        (np.array([[1, 2, 3, 0.5], [np.inf, 0, 0, 0]], np.float32).tobytes(), "point 1 is not"),
    ],
    ids=["17-bytes", "33-bytes", "nan", "inf"],
)
def test_gridmap_bad_scan_exits_2(tmp_path, capsys, data, message):
    scan = _scan(tmp_path, data)
    argv = ["gridmap", str(scan), "--out", str(tmp_path / "g.npz")]
    err = check_refused(capsys, argv, scan, message)
    assert len(err.strip().splitlines()) == 1


def test_gridmap_empty_scan_works(tmp_path, capsys):
    scan = _scan(tmp_path, b"")
    assert main(["gridmap", str(scan), "--out", str(tmp_path / "g.npz"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_points"] == 0 and out["occupied_cells"] == 0 and out["observed_cells"] == 0


def test_gridmap_scan_over_the_point_limit_or_a_fifo_exits_2_at_once(tmp_path, capsys):
    from flowcore.kitti.velodyne import MAX_SCAN_POINTS

    huge = tmp_path / "huge.bin"
    with open(huge, "wb") as f:
        f.truncate(16 * (MAX_SCAN_POINTS + 16))
    argv = ["gridmap", str(huge), "--out", str(tmp_path / "g.npz")]
    check_refused(capsys, argv, huge, "more than the limit of 16,777,216")
    fifo = tmp_path / "fifo.bin"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    check_refused(
        capsys, ["gridmap", str(fifo), "--out", str(tmp_path / "g.npz")], fifo, "not a regular file"
    )
    assert time.monotonic() - t0 < 5


def test_gridmap_ten_million_points_bounded_time_and_memory(tmp_path):
    """10 million points (80 x a real scan) are gridded, in a fresh process: bounded time
    and peak memory (measured ~1.5 s and ~0.6 GB on the 2-core dev machine)."""
    n = 10_000_000
    rng = np.random.default_rng(0)
    pts = np.empty((n, 4), np.float32)
    pts[:, :2] = rng.uniform(-40, 40, (n, 2))
    pts[:, 2] = rng.uniform(-2, 2, n)
    pts[:, 3] = 0.5
    scan = tmp_path / "big.bin"
    pts.tofile(scan)
    inside = int(((np.abs(pts[:, 0]) < 30) & (np.abs(pts[:, 1]) < 30)).sum())
    del pts
    # The peak is this process's own: VmHWM of its address space. getrusage's ru_maxrss
    # would also count the parent's resident pages at the fork (Linux keeps the pre-exec
    # high-water mark), which made this test see the pytest process's ~2 GB.
    code = (
        "import re, sys; from flowcore.cli import main; "
        f"rc = main(['gridmap', {str(scan)!r}, '--out', {str(tmp_path / 'big.npz')!r}, '--json']); "
        "hwm = re.search(r'VmHWM:\\s+(\\d+) kB', open('/proc/self/status').read()).group(1); "
        "print('MAXRSS_KB', hwm, file=sys.stderr); "
        "sys.exit(rc)"
    )
    import subprocess

    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env=cli_env(),
        cwd=REPO,
    )
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["n_points"] == n and summary["n_points_in_grid"] == inside
    rss_gb = int(re.search(r"MAXRSS_KB (\d+)", proc.stderr).group(1)) / 2**20
    assert rss_gb < 2.0, f"peak RSS {rss_gb:.2f} GB"
    assert wall < 60, f"{wall:.1f} s"


# ------------------------------------------------------------------ poses (eval-odometry)


def test_eval_odometry_bad_poses_exit_2(tmp_path, capsys):
    gt = tmp_path / "gt.txt"
    gt.write_text("".join(pose_line(np.eye(4)) + "\n" for _ in range(3)))
    est = tmp_path / "est.txt"
    est.write_text(pose_line(np.eye(4)) + "\n" + " ".join(["0"] * 11) + "\n")
    argv = ["eval-odometry", "--gt", str(gt), "--est", str(est)]
    check_refused(capsys, argv, est, r":2: expected 12 numbers like the first line, got 11")
    bad = np.eye(4)
    bad[:3, :3] = np.diag([1.0, -1.0, 1.0])
    est.write_text(pose_line(np.eye(4)) + "\n" + pose_line(bad) + "\n")
    check_refused(capsys, argv, est, r":2: rotation is a reflection")
    argv = ["eval-odometry", "--gt", str(tmp_path / "missing.txt"), "--est", str(est)]
    check_refused(capsys, argv, tmp_path / "missing.txt", "does not exist")


# ------------------------------------------------------------------ sequences (eval, serve)


def _eval(root: Path, seq: str = "09", *extra: str) -> list[str]:
    return ["eval", "--seq", seq, "--data", str(root), *extra]


def test_eval_data_root_that_is_a_file_or_missing(tmp_path, capsys):
    f = tmp_path / "kitti.tar"
    f.write_bytes(b"x")
    check_refused(capsys, _eval(f), f, "KITTI data root is a file, expected a folder")
    check_refused(capsys, _eval(tmp_path / "nope"), tmp_path / "nope", "does not exist")
    check_refused(capsys, _eval(tmp_path), tmp_path, "not a KITTI root")


def test_eval_gap_calib_labels_and_bad_scan_in_a_sequence(tmp_path, capsys):
    d = write_odometry(tmp_path / "gap", n=4)
    (d / "velodyne/000002.bin").unlink()
    check_refused(
        capsys,
        _eval(tmp_path / "gap"),
        d / "velodyne/000002.bin",
        "does not exist, but frame 3 does",
    )

    d = write_odometry(tmp_path / "calib")
    kept = [ln for ln in (d / "calib.txt").read_text().splitlines() if not ln.startswith("P2:")]
    (d / "calib.txt").write_text("\n".join(kept) + "\n")
    check_refused(capsys, _eval(tmp_path / "calib"), d / "calib.txt", "missing key 'P2'")

    base = write_tracking(tmp_path / "trk")
    label = base / "label_02/0000.txt"
    label.write_text(label.read_text().replace("Car", "Hovercraft", 1))
    check_refused(capsys, _eval(tmp_path / "trk", "0000"), label, ":1: unknown class 'Hovercraft'")
    label.write_text("0 1 Car 0 0 -1.5\n")
    check_refused(capsys, _eval(tmp_path / "trk", "0000"), label, ":1: expected 17 fields")

    d = write_odometry(tmp_path / "odd", n=3)  # found while evaluating, after the model loads
    (d / "velodyne/000001.bin").write_bytes(b"\0" * 100)
    check_refused(
        capsys, _eval(tmp_path / "odd"), d / "velodyne/000001.bin", "100 bytes is not a multiple"
    )


@pytest.mark.parametrize("content", [b"just text\n", b""], ids=["text", "empty"])
def test_eval_foreign_checkpoint_exits_2(tmp_path, capsys, content):
    write_odometry(tmp_path)
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(content)
    argv = _eval(tmp_path, "09", "--checkpoint", str(ckpt))
    check_refused(capsys, argv, ckpt, "not a readable checkpoint")
    check_refused(
        capsys,
        _eval(tmp_path, "09", "--checkpoint", str(tmp_path / "no.pt")),
        tmp_path / "no.pt",
        "does not exist",
    )


def test_serve_refuses_a_data_root_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "root"
    f.write_text("")
    argv = ["serve", "--data", str(f), "--port", "18911", "--viser-port", "18912"]
    check_refused(capsys, argv, f, "KITTI data root is a file")


# ------------------------------------------------------------------ real processes


def test_fresh_process_exit_status_and_one_line(tmp_path):
    f = tmp_path / "root.txt"
    f.write_text("x")
    rc, out, err = run_cli("eval", "--seq", "09", "--data", str(f))
    assert rc == 2 and out == "" and "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        f"flowviz eval: {f}: KITTI data root is a file, expected a folder"
    )
    scan = _scan(tmp_path, b"\0" * 17)
    flowviz = shutil.which("flowviz") or str(Path(sys.executable).with_name("flowviz"))
    import subprocess

    proc = subprocess.run(
        [flowviz, "gridmap", str(scan), "--out", str(tmp_path / "g.npz")],
        capture_output=True,
        text=True,
        timeout=60,
        env=cli_env(),
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (
        f"flowviz gridmap: {scan}: size 17 bytes is not a multiple of 16 (4 float32 per point)"
    )


def test_chmod_000_files_exit_2_with_permission_denied(tmp_path):
    prefix = can_deny_reads(tmp_path)
    if prefix is None:
        pytest.skip("running as root and setpriv cannot drop CAP_DAC_OVERRIDE here")
    d = write_odometry(tmp_path / "kitti")
    scan = d / "velodyne/000001.bin"
    calib = d / "calib.txt"
    for p in (scan, calib):
        p.chmod(0)
    try:
        rc, _, err = run_cli("gridmap", str(scan), "--out", str(tmp_path / "g.npz"), prefix=prefix)
        assert rc == 2 and "Traceback" not in err
        assert (
            message_of(err, "gridmap")
            == f"flowviz gridmap: {scan}: cannot be read (Permission denied)"
        )
        rc, _, err = run_cli(
            "eval", "--seq", "09", "--data", str(tmp_path / "kitti"), prefix=prefix
        )
        assert rc == 2 and "Traceback" not in err
        assert (
            message_of(err, "eval") == f"flowviz eval: {calib}: cannot be read (Permission denied)"
        )
        calib.chmod(0o644)
        (d / "velodyne").chmod(0)
        rc, _, err = run_cli(
            "eval", "--seq", "09", "--data", str(tmp_path / "kitti"), prefix=prefix
        )
        assert rc == 2 and "Traceback" not in err
        assert (
            message_of(err, "eval")
            == f"flowviz eval: {d / 'velodyne'}: cannot be read (Permission denied)"
        )
    finally:
        (d / "velodyne").chmod(0o755)
        for p in (scan, calib):
            p.chmod(0o644)


def test_chmod_000_readers_raise_unreadable_file_error(tmp_path):
    """Every reader on a mode-000 file or folder, in one unprivileged process."""
    prefix = can_deny_reads(tmp_path)
    if prefix is None:
        pytest.skip("running as root and setpriv cannot drop CAP_DAC_OVERRIDE here")
    root = tmp_path / "kitti"
    d = write_odometry(root)
    img_root = tmp_path / "with_images"  # a sequence whose only unreadable file is an image
    d_img = write_odometry(img_root, images=True)
    base = write_tracking(tmp_path / "trk")
    targets = {
        "scan": d / "velodyne/000001.bin",
        "poses": root / "poses/09.txt",
        "labels": base / "label_02/0000.txt",
        "image": d_img / "image_2/000001.png",
        "oxts_dir": base / "oxts",
    }
    for p in targets.values():
        p.chmod(0)
    script = f"""
import json
from flowcore.errors import UnreadableFileError
from flowcore.kitti import open_kitti, sequence_images, KittiOdometrySequence
from flowcore.kitti.formats import read_velodyne_bin, read_poses, read_tracking_labels
t = {{k: v for k, v in { ({k: str(v) for k, v in targets.items()})!r}.items()}}
calls = {{
    "scan": lambda: read_velodyne_bin(t["scan"]),
    "poses": lambda: read_poses(t["poses"]),
    "labels": lambda: read_tracking_labels(t["labels"]),
    "image": lambda: sequence_images(KittiOdometrySequence({str(img_root)!r}, "09")),
    "oxts_dir": lambda: open_kitti({str(tmp_path / "trk")!r}, "0000"),
}}
out = {{}}
for k, call in calls.items():
    try:
        call()
        out[k] = "no error"
    except UnreadableFileError as exc:
        out[k] = str(exc)
    except Exception as exc:
        out[k] = f"{{type(exc).__name__}}: {{exc}}"
print(json.dumps(out))
"""
    import subprocess

    try:
        proc = subprocess.run(
            [*prefix, sys.executable, "-c", script],
            capture_output=True,
            text=True,
            timeout=60,
            env=cli_env(),
            cwd=REPO,
        )
    finally:
        for p in targets.values():
            p.chmod(0o755 if p.is_dir() else 0o644)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    for key, path in targets.items():
        want = f"{path}: cannot be read (Permission denied)"
        if key == "oxts_dir":  # the OS names the file it could not stat below the folder
            want = f"{path / '0000.txt'}: cannot be read (Permission denied)"
        assert got[key] == want, (key, got[key])


def test_chmod_000_checkpoint_exits_2(tmp_path):
    prefix = can_deny_reads(tmp_path)
    if prefix is None:
        pytest.skip("running as root and setpriv cannot drop CAP_DAC_OVERRIDE here")
    write_odometry(tmp_path / "kitti")
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"x")
    ckpt.chmod(0)
    try:
        rc, _, err = run_cli(
            "eval",
            "--seq",
            "09",
            "--data",
            str(tmp_path / "kitti"),
            "--checkpoint",
            str(ckpt),
            prefix=prefix,
        )
    finally:
        ckpt.chmod(0o644)
    assert rc == 2 and "Traceback" not in err


def test_unreadable_sequences_folder_is_refused_by_the_app_catalogue(tmp_path):
    prefix = can_deny_reads(tmp_path)
    if prefix is None:
        pytest.skip("running as root and setpriv cannot drop CAP_DAC_OVERRIDE here")
    root = tmp_path / "kitti"
    (root / "sequences" / "00").mkdir(parents=True)
    (root / "sequences").chmod(0o111)  # enter but not list
    try:
        code = (
            "import sys; from pathlib import Path; from app.catalogue import discover_kitti_ids\n"
            "from flowcore.errors import UnreadableFileError\n"
            "try:\n    discover_kitti_ids(Path(sys.argv[1]))\n"
            "except UnreadableFileError as e:\n    print(e); sys.exit(2)\n"
        )
        proc = subprocess.run(
            [*prefix, sys.executable, "-c", code, str(root)],
            capture_output=True,
            text=True,
            timeout=60,
            env=cli_env(),
            cwd=REPO,
        )
    finally:
        (root / "sequences").chmod(0o755)
    assert proc.returncode == 2, proc.stderr
    assert "cannot be read (Permission denied)" in proc.stdout and "Traceback" not in proc.stderr
