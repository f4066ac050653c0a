"""Precision choice for inference, and bf16 autocast flows close to float32 ones."""

import pytest
import torch

from flowcore.model import ModelConfig
from flowcore.model.precision import cpu_has_fast_bf16, resolve_precision
from flowcore.pipeline import FlowPipeline

# a trained network's numbers, or float kernels: CI also runs these on an emulated AVX2 CPU
pytestmark = pytest.mark.numerics


def test_resolve_precision():
    assert resolve_precision("fp32") is False
    assert resolve_precision("bf16") is True
    assert resolve_precision("auto") is cpu_has_fast_bf16()
    with pytest.raises(ValueError, match="precision"):
        resolve_precision("fp16")


def test_bf16_autocast_flows_are_float32_and_close():
    from flowcore.model.flownetc import init_weights

    pipe = FlowPipeline.untrained(ModelConfig(width_mult=0.25, reduced_field=True))
    init_weights(pipe.model, leaky_slope=0.1, head_gain=0.1)
    torch.manual_seed(0)
    x1, x2 = torch.rand(1, 5, 64, 64), torch.rand(1, 5, 64, 64)
    fw32, bw32 = pipe.infer(x1, x2)
    from dataclasses import replace

    fw16, bw16 = replace(pipe, bf16_autocast=True).infer(x1, x2)
    assert fw16.dtype == torch.float32 and fw16.shape == fw32.shape
    scale = fw32.abs().max().item()
    assert scale > 0 and (fw16 - fw32).abs().max().item() < 0.1 * scale
