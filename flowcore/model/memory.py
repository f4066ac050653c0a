"""Memory a configured FlowNetC needs, estimated before anything is allocated.

A config (or a checkpoint's model config) with ``width_mult: 1000`` asks for a network of
about 4e13 parameters; building it tried to allocate 819 GB and then died. The network
is built on PyTorch's ``meta`` device, which records shapes and allocates nothing, to
count the parameters. Training keeps four float32 copies of them (weights, gradients and
Adam's two moments); the activations are estimated from the largest feature map, the
first convolution's, for the forward and backward pass of both directions.
"""

from __future__ import annotations

from flowcore.model.config import ModelConfig

BYTES_PER_FLOAT = 4
# The most memory a config may ask for. The shipped configs ask for 0.3 to 2.5 GB; a
# machine of this project has 16 to 128 GB.
MAX_MODEL_BYTES = 32 * 10**9
# FlowNetC keeps about this many first-convolution-sized activations per frame and
# direction alive for the backward pass (measured from the layer list: the encoder,
# the correlation and the decoder together, ~12 at full width).
_ACTIVATION_FACTOR = 12


def count_parameters(config: ModelConfig) -> int:
    """Parameters of ``build_model(config)``, counted on the meta device (no memory)."""
    import torch

    from flowcore.model import build_model

    with torch.device("meta"):
        model = build_model(config)
    return sum(p.numel() for p in model.parameters())


def training_bytes(config: ModelConfig, *, batch: int = 1, cells: int = 400) -> tuple[int, int]:
    """(parameters, estimated bytes) to train ``config`` on ``batch`` grids of
    ``cells`` x ``cells`` (module docstring)."""
    n = count_parameters(config)
    first_channels = max(1, round(64 * config.width_mult))
    act = batch * 2 * 2 * first_channels * (cells // 2) ** 2 * _ACTIVATION_FACTOR
    return n, BYTES_PER_FLOAT * (4 * n + act)


def check_training_memory(config: ModelConfig, *, batch: int = 1, cells: int = 400) -> None:
    """ValueError stating the estimate when ``config`` needs more than MAX_MODEL_BYTES."""
    _check_size_fields(config)
    n, need = training_bytes(config, batch=batch, cells=cells)
    if need > MAX_MODEL_BYTES:
        raise ValueError(
            f"model: this configuration needs about {_gb(need)} to train ({n:.3g} parameters "
            f"at width_mult {config.width_mult}, corr channels {config.corr_channels}, batch "
            f"{batch} of {cells} x {cells} cells), more than the limit of {_gb(MAX_MODEL_BYTES)}; "
            "refusing to build it"
        )


def check_model_memory(config: ModelConfig) -> None:
    """ValueError stating the estimate when the weights alone exceed MAX_MODEL_BYTES."""
    _check_size_fields(config)
    n = count_parameters(config)
    if BYTES_PER_FLOAT * n > MAX_MODEL_BYTES:
        raise ValueError(
            f"model: this configuration has {n:.3g} parameters ({_gb(BYTES_PER_FLOAT * n)} of "
            f"weights at width_mult {config.width_mult}, corr channels "
            f"{config.corr_channels}), more than the limit of {_gb(MAX_MODEL_BYTES)}; "
            "refusing to build it"
        )


def _check_size_fields(config: ModelConfig) -> None:
    """Refuse sizes whose parameter count would not even fit the meta device's int64
    shapes, before counting (e.g. ``max_displacement: 1e12``)."""
    width = 64 * config.width_mult * 16  # the widest convolution (conv6: 1024 at width 1)
    if width > 2**20 or config.corr_channels > 2**20 or config.in_channels > 2**16:
        raise ValueError(
            f"model: width_mult {config.width_mult}, in_channels {config.in_channels} and "
            f"{config.corr_channels} correlation channels ask for a network beyond any "
            f"memory (limit {_gb(MAX_MODEL_BYTES)}); refusing to build it"
        )


def _gb(n: float) -> str:
    return f"{n / 1e9:,.1f} GB" if n < 1e12 else f"{n / 1e12:,.3g} TB"
