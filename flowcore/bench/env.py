"""What every ``flowviz bench`` and ``flowviz eval`` JSON records about the machine it ran
on (DESIGN.md): speed and the last digits of a network's output depend on it.

Keys: ``cpu_capability`` (torch's ATen dispatch level: "AVX512", "AVX2", "DEFAULT", ...;
``ATEN_CPU_CAPABILITY`` lowers it), ``onednn_max_isa`` (``ONEDNN_MAX_CPU_ISA`` or null),
``cpu_fast_bf16`` (bf16 units usable at that level), ``bf16`` (the network ran under bf16),
``runtime`` and ``precision`` of the network, ``threads`` (torch's intra-op threads),
``torch_version``, ``numpy_version``.
"""

from __future__ import annotations

import os


def cpu_capability() -> str:
    """torch's CPU capability string (after ``ATEN_CPU_CAPABILITY``)."""
    import torch

    return str(torch.backends.cpu.get_cpu_capability())


def bench_environment(
    *, bf16: bool = False, runtime: str = "pytorch-eager", precision: str | None = None
) -> dict:
    """The keys of the module docstring; ``precision`` defaults to "bf16" or "fp32"."""
    import numpy as np
    import torch

    from flowcore.model.precision import cpu_has_fast_bf16

    return {
        "cpu_capability": cpu_capability(),
        "onednn_max_isa": os.environ.get("ONEDNN_MAX_CPU_ISA"),
        "cpu_fast_bf16": cpu_has_fast_bf16(),
        "bf16": bool(bf16),
        "runtime": runtime,
        "precision": precision or ("bf16" if bf16 else "fp32"),
        "threads": torch.get_num_threads(),
        "torch_version": torch.__version__,
        "numpy_version": np.__version__,
    }


def with_environment(result: dict, **defaults) -> dict:
    """``result`` with the environment keys added where it does not set them itself."""
    env = bench_environment(
        bf16=result.get("bf16", defaults.get("bf16", False)),
        runtime=result.get("runtime", defaults.get("runtime", "pytorch-eager")),
        precision=result.get("precision", defaults.get("precision")),
    )
    return {**env, **result}
