"""The synthetic KITTI twin: a procedural town, traffic and an HDL-64E, with ground truth.

Entry points (imported lazily, so ``flowcore.sim.materials`` stays light for a renderer):
:class:`~flowcore.sim.twin.TwinSequence`, :func:`~flowcore.sim.twin.open_twin` and
:func:`~flowcore.sim.twin.write_sequence`. ``docs/sim.md`` describes the model.
"""

from __future__ import annotations

__all__ = ["TwinSequence", "open_twin", "write_sequence"]


def __getattr__(name: str):
    if name in __all__:
        from flowcore.sim import twin

        return getattr(twin, name)
    raise AttributeError(f"module 'flowcore.sim' has no attribute {name!r}")
