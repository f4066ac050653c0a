"""Frames written by worker processes are the bytes written by one process."""

from __future__ import annotations

import subprocess
import sys

from flowcore.sim.twin import write_sequence

SCRIPT = "from flowcore.sim.twin import write_sequence; write_sequence('04', {out!r}, 4, 0, progress=False, workers=2)"


def test_worker_processes_write_the_same_files(tmp_path):
    par, seq = tmp_path / "par", tmp_path / "seq"
    # a fresh interpreter: this one may have used Embree already, and then never forks
    subprocess.run([sys.executable, "-c", SCRIPT.format(out=str(par))], check=True, timeout=120)
    write_sequence("04", seq, 4, 0, progress=False, workers=1)
    files = sorted(p.relative_to(seq) for p in seq.rglob("*") if p.is_file())
    assert len([f for f in files if f.suffix == ".bin"]) == 4
    for f in files:
        assert (par / f).read_bytes() == (seq / f).read_bytes(), f
