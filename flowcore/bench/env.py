"""The environment every ``bench`` JSON records (DESIGN.md): which CPU kernels torch
dispatches to, whether bf16 was used, the network's runtime and precision, the threads,
and the library versions, so that two numbers are only compared when these agree."""

from __future__ import annotations

import numpy as np
import torch


def bench_environment(bf16: bool, runtime: str, precision: str) -> dict:
    """``cpu_capability`` (torch.backends.cpu.get_cpu_capability(): e.g. "AVX512", "AVX2",
    as ATEN_CPU_CAPABILITY sets it), ``bf16``, ``runtime`` (e.g. "eager", "none" where no
    network runs), ``precision`` (e.g. "fp32"), ``threads`` (torch.get_num_threads()),
    ``torch_version`` and ``numpy_version``."""
    return {
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "bf16": bool(bf16),
        "runtime": str(runtime),
        "precision": str(precision),
        "threads": int(torch.get_num_threads()),
        "torch_version": torch.__version__,
        "numpy_version": np.__version__,
    }
