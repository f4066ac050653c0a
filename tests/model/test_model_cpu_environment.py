"""The environment keys every bench and eval JSON carries (issue 15), and bf16's "auto"
following the CPU capability torch dispatches to (an emulated AVX2 machine picks fp32)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from flowcore.bench.env import bench_environment, with_environment

KEYS = {"cpu_capability", "bf16", "runtime", "precision", "threads", "torch_version"}


def test_bench_environment_has_the_contract_keys():
    env = bench_environment(bf16=True)
    assert KEYS <= set(env)
    assert env["bf16"] is True and env["precision"] == "bf16"
    assert env["runtime"] == "pytorch-eager" and env["threads"] >= 1


def test_with_environment_keeps_what_a_benchmark_says_itself():
    out = with_environment({"bf16": True, "runtime": "onnxruntime", "x": 1})
    assert out["runtime"] == "onnxruntime" and out["bf16"] is True and out["x"] == 1
    assert KEYS <= set(out)


def _probe(**env: str) -> dict:
    code = (
        "import json, torch; from flowcore.model.precision import resolve_precision;"
        "print(json.dumps({'cap': str(torch.backends.cpu.get_cpu_capability()),"
        " 'auto': resolve_precision('auto')}))"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_auto_precision_is_fp32_on_an_emulated_avx2_cpu():
    got = _probe(ATEN_CPU_CAPABILITY="avx2", ONEDNN_MAX_CPU_ISA="AVX2")
    assert got == {"cap": "AVX2", "auto": False}
    assert _probe(ATEN_CPU_CAPABILITY="default")["auto"] is False
