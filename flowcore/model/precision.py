"""Whether bfloat16 autocast pays on this CPU.

Measured (docs/model.md): with AVX-512 BF16 / AMX units, ``torch.autocast("cpu",
dtype=torch.bfloat16)`` runs the id4 network 2-4x faster than float32, with flows within
0.005 cells on average (0.05 at most) of the float32 ones on the shipped checkpoint; on a
CPU without those units bf16 is emulated and slower than float32.
"""

from __future__ import annotations

import os

import torch


def cpu_has_fast_bf16() -> bool:
    """True when torch reports AVX-512 BF16 or AMX tiles on this CPU AND its dispatch level
    (``torch.backends.cpu.get_cpu_capability()``, lowered by ``ATEN_CPU_CAPABILITY``) is an
    AVX-512 one: on an emulated AVX2 machine (``ATEN_CPU_CAPABILITY=avx2``, as CI runs the
    numerics tests) "auto" then picks float32, as it would on a real AVX2 CPU."""
    if "AVX512" not in str(torch.backends.cpu.get_cpu_capability()).upper():
        return False
    onednn_isa = os.environ.get("ONEDNN_MAX_CPU_ISA", "").upper()
    if onednn_isa and "AVX512" not in onednn_isa and "AMX" not in onednn_isa:
        return False  # oneDNN held below AVX-512: its bf16 kernels are emulated
    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    for name in checks:
        fn = getattr(torch.cpu, name, None)
        try:
            if fn is not None and fn():
                return True
        except RuntimeError:  # pragma: no cover - a torch build without the probe
            continue
    return False


def resolve_precision(precision: str) -> bool:
    """``"fp32"`` | ``"bf16"`` | ``"auto"`` -> whether to run the network under bf16
    autocast (``auto``: when :func:`cpu_has_fast_bf16`)."""
    if precision == "fp32":
        return False
    if precision == "bf16":
        return True
    if precision == "auto":
        return cpu_has_fast_bf16()
    raise ValueError(f"precision must be auto, fp32 or bf16, got {precision!r}")
