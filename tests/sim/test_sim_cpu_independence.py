"""The twin is the same on every CPU (issue 15): twin 09's scans, labels and camera image
are bit-identical whatever torch's CPU capability and thread count, so the data a test or
a benchmark sees never depends on the machine. Each variant renders in a fresh process
with its own empty cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

_HASH = r"""
import hashlib, json, sys
import numpy as np
import torch
from flowcore.sources import open_sequence
seq = open_sequence("09")
out = {"capability": str(torch.backends.cpu.get_cpu_capability()), "threads": torch.get_num_threads()}
for i in (0, 7):
    f = seq.frame(i)
    h = hashlib.sha256()
    h.update(f.points_lidar.tobytes())
    h.update(f.boxes.centre_lidar.tobytes()); h.update(f.boxes.yaw_rad.tobytes())
    h.update(f.gt.instance_id.tobytes()); h.update(f.gt.points_next_lidar.tobytes())
    out[f"frame{i}"] = h.hexdigest()
out["image0"] = hashlib.sha256(np.ascontiguousarray(seq.frame(0).image_2).tobytes()).hexdigest()
print(json.dumps(out))
"""


def _hashes(tmp_path, name: str, **env: str) -> dict:
    full = {**os.environ, "FLOWVIZ_CACHE": str(tmp_path / name), **env}
    res = subprocess.run(
        [sys.executable, "-c", _HASH], env=full, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_twin_frames_are_bit_identical_across_cpu_capabilities_and_threads(tmp_path):
    runs = {
        "native_2": _hashes(tmp_path, "a", OMP_NUM_THREADS="2"),
        "avx2_1": _hashes(
            tmp_path,
            "b",
            ATEN_CPU_CAPABILITY="avx2",
            ONEDNN_MAX_CPU_ISA="AVX2",
            OMP_NUM_THREADS="1",
        ),
        "default_1": _hashes(tmp_path, "c", ATEN_CPU_CAPABILITY="default", OMP_NUM_THREADS="1"),
    }
    assert runs["avx2_1"]["capability"] == "AVX2"
    assert runs["default_1"]["capability"] == "DEFAULT"
    keys = ("frame0", "frame7", "image0")
    ref = {k: runs["native_2"][k] for k in keys}
    for name, r in runs.items():
        assert {k: r[k] for k in keys} == ref, name
