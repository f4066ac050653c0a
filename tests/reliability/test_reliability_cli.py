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
from flowcore.errors import DataFormatError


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


# ------------------------------------------------------------------ unwritable or full output
# (issue 18: gridmap, simulate and train wrote a traceback; extract already exited 2)


def _under_a_file(tmp_path: Path) -> Path:
    """A folder path that cannot be created whoever runs the tests (root included): its
    parent is a regular file."""
    (tmp_path / "plain_file").write_text("x")
    return tmp_path / "plain_file" / "out"


def _toy_config(tmp_path: Path) -> Path:
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(
        "name: t\nmodel: {width_mult: 0.25, reduced_field: true}\n"
        "grid: {extent_m: 19.2, cell_m: 0.15}\ndata: {twin_sequences: [], frames_per_sequence: 4}\n"
        "schedule: {batch_size: 1, lr: 1.0e-4}\nrun: {checkpoint_every: 1, num_threads: 1}\n"
    )
    return cfg


@pytest.fixture
def toy_pairs(monkeypatch):
    """`flowviz train` on an in-memory toy sequence (no twin to build)."""
    sys.path.insert(0, str(REPO / "tests" / "train"))
    from toy_sequence import ToySequence

    from flowcore.train import loop
    from flowcore.train.data import PairSource

    def source(data, grid, **kwargs):
        return PairSource(data, grid, sequences=[ToySequence(4)], **kwargs)

    monkeypatch.setattr(loop, "PairSource", source)


def test_output_under_a_regular_file_exits_2(tmp_path, capsys, toy_pairs):
    out = _under_a_file(tmp_path)
    scan = _scan(tmp_path, np.zeros((5, 4), np.float32).tobytes())
    for argv in (
        ["gridmap", str(scan), "--out", str(out / "g.npz")],
        ["gridmap", str(scan), "--out", str(tmp_path / "g.npz"), "--png", str(out)],
        ["simulate", "--seq", "09", "--frames", "2", "--out", str(out)],
        ["train", "--config", str(_toy_config(tmp_path)), "--out", str(out), "--no-progress"],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "Traceback" not in err
        line = message_of(err, argv[0])
        assert re.fullmatch(
            rf"flowviz {argv[0]}: {re.escape(str(tmp_path))}/plain_file(/out)?: cannot write "
            r"here \((Not a directory|File exists)\)",
            line,
        ), line


def _can_deny_writes(tmp_path: Path) -> tuple[str, ...] | None:
    """The prefix under which a mode-555 folder refuses writes ((): none needed), or None."""
    probe = tmp_path / "ro_probe"
    probe.mkdir()
    probe.chmod(0o555)
    try:
        if os.geteuid() != 0:
            return ()
        prefix = ("setpriv", "--bounding-set=-dac_override,-dac_read_search")
        if shutil.which("setpriv") is None:
            return None
        rc = subprocess.run([*prefix, "touch", str(probe / "x")], capture_output=True).returncode
        return prefix if rc != 0 else None
    finally:
        probe.chmod(0o755)


def test_read_only_output_folder_exits_2_in_a_fresh_process(tmp_path):
    prefix = _can_deny_writes(tmp_path)
    if prefix is None:
        pytest.skip("running as root and setpriv cannot drop CAP_DAC_OVERRIDE here")
    ro = tmp_path / "ro"
    ro.mkdir()
    scan = _scan(tmp_path, np.zeros((5, 4), np.float32).tobytes())
    ro.chmod(0o555)
    try:
        for args in (
            ("gridmap", str(scan), "--out", str(ro / "g.npz")),
            ("simulate", "--seq", "09", "--frames", "2", "--out", str(ro / "twin")),
            ("train", "--config", str(_toy_config(tmp_path)), "--out", str(ro), "--no-progress"),
        ):
            rc, out, err = run_cli(*args, prefix=prefix)
            assert rc == 2 and "Traceback" not in err, err
            line = err.strip().splitlines()[-1]
            assert re.fullmatch(
                rf"flowviz {args[0]}: {re.escape(str(ro))}(/twin)?: cannot write here "
                r"\(Permission denied\)",
                line,
            ), line
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


def test_full_disk_gridmap_exits_2(tmp_path, capsys):
    """A real ENOSPC: the output .npz is a link to /dev/full."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    out = tmp_path / "g.npz"
    out.symlink_to("/dev/full")
    scan = _scan(tmp_path, np.zeros((5, 4), np.float32).tobytes())
    check_refused(
        capsys,
        ["gridmap", str(scan), "--out", str(out)],
        out,
        r"cannot write the outputs \(No space left on device\)$",
    )


def _enospc(*args, **kwargs):
    raise OSError(28, "No space left on device")


def test_full_disk_train_and_simulate_exit_2(tmp_path, capsys, monkeypatch, toy_pairs):
    """ENOSPC simulated where the bytes reach the disk: the fsync of every atomic write
    (train's config, logs and checkpoints; the twin writer's scans, calib and poses)."""
    import flowcore.fileio

    monkeypatch.setattr(flowcore.fileio.os, "fsync", _enospc)
    out, twin = tmp_path / "run", tmp_path / "twin"
    for argv, where in (
        (
            ["train", "--config", str(_toy_config(tmp_path)), "--out", str(out), "--no-progress"],
            out,
        ),
        (["simulate", "--seq", "09", "--frames", "1", "--out", str(twin)], twin),
    ):
        assert main(argv) == 2
        line = message_of(capsys.readouterr().err, argv[0])
        assert re.fullmatch(
            rf"flowviz {argv[0]}: {re.escape(str(where))}/\S+: cannot write the outputs "
            r"\(No space left on device\)",
            line,
        ), line


def test_unreadable_config_exits_2(tmp_path):
    prefix = can_deny_reads(tmp_path)
    if prefix is None:
        pytest.skip("running as root and setpriv cannot drop CAP_DAC_OVERRIDE here")
    cfg = _toy_config(tmp_path)
    cfg.chmod(0)
    try:
        rc, _, err = run_cli(
            "train", "--config", str(cfg), "--out", str(tmp_path / "r"), prefix=prefix
        )
    finally:
        cfg.chmod(0o644)
    assert rc == 2 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == (
        f"flowviz train: {cfg}: cannot be read (Permission denied)"
    )


# ------------------------------------------------------------------ eval --json and huge poses


def _strict_json(text: str):
    """json.loads that refuses Infinity, -Infinity and NaN (not JSON, RFC 8259)."""

    def refuse(name):
        raise AssertionError(f"{name} in the JSON output")

    return json.loads(text, parse_constant=refuse)


def test_pose_translation_1e308_is_refused_at_read_time(tmp_path, capsys):
    from flowcore.kitti.poses import read_poses

    write_odometry(tmp_path)
    poses = tmp_path / "poses" / "09.txt"
    lines = poses.read_text().splitlines()
    T = np.eye(4)
    T[0, 3] = 1e308
    lines[1] = pose_line(T)
    poses.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match=r":2: translation \[1e\+308, 0.0, 0.0\] m is beyond"):
        read_poses(poses)
    check_refused(capsys, _eval(tmp_path, "09", "--json"), poses, r"^.*:2: translation .*1e\+07 m")
    write_odometry(tmp_path / "b")
    gt = tmp_path / "b" / "poses" / "09.txt"
    argv = ["eval-odometry", "--gt", str(gt), "--est", str(poses), "--json"]
    check_refused(capsys, argv, poses, "translation .* is beyond")


def test_eval_json_never_holds_infinity_or_nan(tmp_path, capsys, monkeypatch):
    """A metric that overflows (here patched in) is null in the JSON, named in notes."""
    import flowcore.eval.runner as runner

    real = runner.evaluate

    def overflowing(*args, **kwargs):
        out = real(*args, **kwargs)
        model = next(r for r in out["rows"] if r["method"] == "model")
        model.update(ate_pct=float("inf"), ate_m=float("inf"), rpe_m=float("nan"))
        return out

    monkeypatch.setattr(runner, "evaluate", overflowing)
    write_odometry(tmp_path)
    assert main(_eval(tmp_path, "09", "--json", "--frames", "0:2")) == 0
    out = _strict_json(capsys.readouterr().out)
    model = next(r for r in out["rows"] if r["method"] == "model")
    assert model["ate_pct"] is None and model["ate_m"] is None and model["rpe_m"] is None
    assert "rows[model].ate_m: inf is not a finite number; reported as null" in out["notes"]
    assert "rows[model].rpe_m: nan is not a finite number; reported as null" in out["notes"]


def test_finite_or_null_walks_nested_values():
    from flowcore.jsonsafe import dumps_finite

    text = dumps_finite({"a": [1.0, float("-inf")], "b": {"c": float("nan")}, "notes": ["x"]})
    assert _strict_json(text) == {
        "a": [1.0, None],
        "b": {"c": None},
        "notes": [
            "x",
            "a[1]: -inf is not a finite number; reported as null",
            "b.c: nan is not a finite number; reported as null",
        ],
    }


def test_eval_odometry_json_never_holds_infinity(tmp_path, capsys, monkeypatch):
    """eval-odometry wrote with allow_nan=False: an overflowing metric was a ValueError
    traceback; now it is null, named in notes."""
    import flowcore.cli.eval_odometry as om

    real = om.compute_odometry_metrics

    def overflowing(*args, **kwargs):
        return {**real(*args, **kwargs), "ate_m": float("inf")}

    monkeypatch.setattr(om, "compute_odometry_metrics", overflowing)
    write_odometry(tmp_path, n=3)
    gt = tmp_path / "poses" / "09.txt"
    assert main(["eval-odometry", "--gt", str(gt), "--est", str(gt), "--json"]) == 0
    out = _strict_json(capsys.readouterr().out)
    assert out["ate_m"] is None
    assert out["notes"] == ["ate_m: inf is not a finite number; reported as null"]
