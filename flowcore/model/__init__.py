"""The flow network: FlowNetC on grid maps (Dosovitskiy et al. 2015; paper Section V-B).

``build_model(ModelConfig(...))`` gives a :class:`FlowNetC` whose ``forward(grid_1, grid_2)``
returns multi-scale flows, finest first, in input-grid cells; :func:`upsample_flow` brings one
to full resolution. See docs/model.md for the layout, the units and the measured speed.
"""

from flowcore.model.config import ModelConfig
from flowcore.model.correlation import CORRELATION_METHODS, correlation, correlation_reference
from flowcore.model.flownetc import FlowNetC, build_model, upsample_flow

__all__ = [
    "CORRELATION_METHODS",
    "FlowNetC",
    "ModelConfig",
    "build_model",
    "correlation",
    "correlation_reference",
    "upsample_flow",
]
